"""Asking an OpenAI-compatible server (OpenAI, vLLM, SGLang, Ollama, ...) until an answer
validates, through the ``openai`` client.

Failure policy: the openai client retries timeouts, connection errors and HTTP 408/409/429/5xx
with its own backoff (honouring ``Retry-After``); an answer that does not validate is asked for
again here. Every request counts against one budget of ``retries + 1`` tries per clip. Other
4xx are not retried (the same request fails the same way): :class:`HttpStatusError`; a clip
whose tries all fail is :class:`VlmFailure`.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from typing import Any

import openai

from silog.annotate.vlm_answer import InvalidAnswer, VlmAnswer, parse_answer
from silog.annotate.vlm_config import VlmConfig
from silog.annotate.vlm_prompt import SYSTEM_PROMPT

FRAME_HEADER = "X-Silog-Frame"  # lets proxies and test servers tell clips apart
ERROR_CHARS = 300  # an error message kept in stats is cut to this length
DETAIL_CHARS = 200  # of a non-2xx reply's body
# The openai client needs a key; a local server without one gets no Authorization header.
NO_KEY = "no-key"


class HttpStatusError(Exception):
    """A non-2xx reply; ``retryable`` for 429 and 5xx."""

    def __init__(self, status: int, detail: str) -> None:
        self.status = status
        self.retryable = status == 429 or status >= 500
        super().__init__(f"HTTP {status}: {detail}" if detail else f"HTTP {status}")


class VlmFailure(Exception):
    """Every try for a clip failed."""


class ChatClient:
    """One chat-completions conversation per clip, retried within its budget. Thread-safe."""

    def __init__(self, config: VlmConfig) -> None:
        self.config = config
        self._openai = openai.OpenAI(
            base_url=config.base_url,
            api_key=config.api_key or NO_KEY,
            timeout=config.timeout_s,
            max_retries=config.retries,
        )
        self._lock = threading.Lock()
        self._counts = {"requests": 0, "retries": 0}

    def counts(self) -> dict[str, int]:
        """Requests sent and, of them, the retries (every try after a clip's first)."""
        with self._lock:
            return dict(self._counts)

    def answer(self, frame_name: str, prompt: str, image: bytes) -> VlmAnswer:
        """Ask until an answer validates, the error is permanent, or the tries run out."""
        tries = self.config.retries + 1
        sent = reasks = 0
        last: BaseException | None = None
        try:
            while sent < tries:
                if reasks:
                    time.sleep(self.config.backoff_s * 2 ** (reasks - 1))
                finished: list[openai.CallFinishedEvent] = []
                client = self._openai.with_options(
                    max_retries=tries - sent - 1, on_call_finished=finished.append
                )
                try:
                    completion = self._create(client, frame_name, prompt, image)
                    return parse_answer(message_content(completion))
                except InvalidAnswer as exc:
                    last = exc
                    reasks += 1
                except openai.APIStatusError as exc:
                    error = HttpStatusError(exc.status_code, _detail(exc.response.text))
                    if not error.retryable:
                        raise error from None
                    last = error  # the openai client's retries ran out
                    break
                except openai.APIConnectionError as exc:  # timeouts included
                    last = exc
                    break
                finally:
                    sent += max(1, finished[-1].attempts_sent) if finished else 1
        finally:
            with self._lock:
                self._counts["requests"] += sent
                self._counts["retries"] += sent - 1
        raise VlmFailure(f"{sent} tries failed, last: {describe(last)}")

    def _create(self, client: openai.OpenAI, frame_name: str, prompt: str, image: bytes) -> Any:
        parts: list[dict[str, Any]] = [{"type": "text", "text": prompt}]
        if image:
            url = "data:image/jpeg;base64," + base64.b64encode(image).decode("ascii")
            parts.append({"type": "image_url", "image_url": {"url": url}})
        headers: dict[str, Any] = {FRAME_HEADER: frame_name}
        if not self.config.api_key:
            headers["Authorization"] = openai.Omit()
        try:
            return client.chat.completions.create(
                model=self.config.model,
                temperature=self.config.temperature,
                messages=[
                    {"role": "system", "content": SYSTEM_PROMPT},
                    {"role": "user", "content": parts},
                ],
                response_format={"type": "json_object"} if self.config.json_mode else openai.omit,
                extra_headers=headers,
            )
        except (json.JSONDecodeError, openai.APIResponseValidationError):
            raise InvalidAnswer("reply is not a chat completion") from None


def message_content(completion: Any) -> str:
    """``choices[0].message.content`` of a chat-completions reply."""
    try:
        content = completion.choices[0].message.content
    except (AttributeError, IndexError, KeyError, TypeError):
        raise InvalidAnswer("reply has no choices[0].message.content") from None
    if isinstance(content, list):  # some servers return content parts even for text
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    if not isinstance(content, str) or not content.strip():
        raise InvalidAnswer("reply content is empty")
    return content


def describe(exc: BaseException | None) -> str:
    """An error as one line for the stats, at most ``ERROR_CHARS`` long."""
    if exc is None:
        return "no tries"
    if isinstance(exc, VlmFailure | HttpStatusError | ValueError):
        text = str(exc)
    else:
        text = f"{type(exc).__name__}: {exc}"
        if exc.__cause__ is not None:  # the openai client's errors wrap the transport's
            text += f" ({type(exc.__cause__).__name__}: {exc.__cause__})"
    return text[:ERROR_CHARS]


def _detail(text: str) -> str:
    return " ".join(text.split())[:DETAIL_CHARS]
