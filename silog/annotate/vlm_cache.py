"""The ``vlm`` annotator's disk cache: one validated answer per file, named by frame and by a
digest of everything the request was made of, so a rerun costs nothing and a changed prompt,
image or model asks again."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import tempfile
from collections.abc import Iterable
from pathlib import Path

from silog.annotate.vlm_answer import VlmAnswer, validate_answer

log = logging.getLogger(__name__)


class AnswerCache:
    """Answers under ``directory``; a missing or unreadable entry is simply asked for again."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory

    def path(self, frame_name: str, request: Iterable[bytes]) -> Path:
        """The entry of ``frame_name`` asked with the ``request`` parts (model, prompts, image)."""
        digest = hashlib.sha256()
        for part in request:
            digest.update(len(part).to_bytes(8, "little"))  # length-prefixed: no ambiguity
            digest.update(part)
        safe_name = re.sub(r"[^A-Za-z0-9._-]", "_", frame_name)
        return self.directory / f"{safe_name}.{digest.hexdigest()[:16]}.json"

    @staticmethod
    def read(path: Path) -> VlmAnswer | None:
        """The cached answer, or None when absent or unreadable (it is then asked for again)."""
        try:
            return validate_answer(json.loads(path.read_text(encoding="utf-8")))
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:  # InvalidAnswer and JSONDecodeError are ValueErrors
            log.warning("vlm: ignoring unreadable cache file %s: %s", path, exc)
            return None

    @staticmethod
    def write(path: Path, answer: VlmAnswer) -> None:
        # Temp file + os.replace: a killed run never leaves a half-written entry behind.
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, temp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as handle:
                    json.dump(answer.to_json(), handle, ensure_ascii=False, indent=1)
                os.replace(temp, path)
            except BaseException:
                Path(temp).unlink(missing_ok=True)
                raise
        except OSError as exc:  # the answer is good; losing its cache entry only costs a rerun
            log.warning("vlm: cannot write cache file %s: %s", path, exc)
