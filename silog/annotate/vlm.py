"""The ``vlm`` annotator: one OpenAI-compatible chat-completions call per clip.

The pieces, one module each: the prompt (:mod:`silog.annotate.vlm_prompt`), the front-3 image
(:mod:`silog.annotate.vlm_images`), the answer's validation (:mod:`silog.annotate.vlm_answer`),
the server and its retries (:mod:`silog.annotate.vlm_client`), the disk cache
(:mod:`silog.annotate.vlm_cache`) and the settings (:mod:`silog.annotate.vlm_config`).

A clip whose tries all fail gets the rules annotator's proposal (``source="rules"``) and its
error is kept in :meth:`VlmAnnotator.stats`: one bad clip never aborts a run. Validated answers
are cached per frame so a rerun costs nothing.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

from silog.annotate.intents import RuleIntent
from silog.annotate.meta_actions import MetaActions
from silog.annotate.proposal import Proposal
from silog.annotate.rules import RulesAnnotator
from silog.annotate.vlm_cache import AnswerCache
from silog.annotate.vlm_client import ChatClient, describe
from silog.annotate.vlm_config import VlmConfig
from silog.annotate.vlm_images import stitch_front3
from silog.annotate.vlm_prompt import SYSTEM_PROMPT, build_prompt
from silog.logformat.clips import ClipInput

log = logging.getLogger(__name__)


class VlmAnnotator:
    """Intent, CoT and VQA from a VLM; rules when the VLM cannot answer. Thread-safe."""

    name = "vlm"
    version = "1"
    needs_images = True

    def __init__(self, config: VlmConfig) -> None:
        self.config = config
        self._client = ChatClient(config)
        self._cache = AnswerCache(config.cache_dir) if config.cache_dir is not None else None
        self._fallback = RulesAnnotator()
        self._lock = threading.Lock()
        self._counts = {"cache_hits": 0, "failures": 0}
        self._errors: list[tuple[str, str]] = []

    def __getstate__(self) -> VlmConfig:
        # Sent to worker processes as its settings; each process counts for itself.
        return self.config

    def __setstate__(self, config: VlmConfig) -> None:
        self.__init__(config)  # type: ignore[misc]

    def stats(self) -> dict[str, Any]:
        """Counters since construction and the ``(frame_name, error)`` of each fallback."""
        requests = self._client.counts()
        with self._lock:
            return {
                "requests": requests["requests"],
                "cache_hits": self._counts["cache_hits"],
                "retries": requests["retries"],
                "failures": self._counts["failures"],
                "errors": list(self._errors),
            }

    def annotate_batch(
        self, items: list[tuple[ClipInput, MetaActions | None, RuleIntent | None]]
    ) -> list[Proposal]:
        if len(items) <= 1:
            return [self.annotate(*item) for item in items]
        with ThreadPoolExecutor(max_workers=self.config.concurrency) as pool:
            return list(pool.map(lambda item: self.annotate(*item), items))

    def annotate(
        self, clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None
    ) -> Proposal:
        try:
            return self._ask(clip, actions, rule)
        except Exception as exc:  # a failed clip must never abort the run: fall back
            error = describe(exc)
            with self._lock:
                self._counts["failures"] += 1
                self._errors.append((clip.frame_name, error))
            log.warning("vlm: %s falls back to rules: %s", clip.frame_name, error)
            return replace(self._fallback.annotate(clip, actions, rule), source="rules")

    def _ask(
        self, clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None
    ) -> Proposal:
        prompt = build_prompt(clip, actions, rule)
        image = stitch_front3(clip.front_images, self.config.max_image_width)
        if self._cache is None:
            return self._client.answer(clip.frame_name, prompt, image).proposal()
        request = (self.config.model.encode(), SYSTEM_PROMPT.encode(), prompt.encode(), image)
        path = self._cache.path(clip.frame_name, request)
        cached = self._cache.read(path)
        if cached is not None:
            with self._lock:
                self._counts["cache_hits"] += 1
            return cached.proposal()
        answer = self._client.answer(clip.frame_name, prompt, image)
        self._cache.write(path, answer)
        return answer.proposal()
