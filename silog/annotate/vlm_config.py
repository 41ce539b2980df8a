"""Where and how the ``vlm`` annotator asks: an OpenAI-compatible server (OpenAI, vLLM,
SGLang, Ollama, ...) and the settings of its calls, from options or the environment."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any


class VlmError(ValueError):
    """A configuration problem: missing base URL or model, a bad setting."""


@dataclass(frozen=True)
class VlmConfig:
    """Where and how to ask. ``retries`` counts the tries after the first one."""

    base_url: str
    model: str
    api_key: str = field(default="", repr=False)  # never printed, logged or cached
    timeout_s: float = 60.0  # per socket operation (connect, each read, each write)
    retries: int = 3
    concurrency: int = 4
    cache_dir: Path | None = None
    max_image_width: int = 1536
    temperature: float = 0.0
    # The wait before asking again after an answer that did not validate: backoff_s * 2 ** (k - 1)
    # before the k-th such try. Failed requests wait as the openai client's retries do.
    backoff_s: float = 0.2
    json_mode: bool = True  # send response_format json_object; off for servers that reject it

    def __post_init__(self) -> None:
        if not self.base_url:
            raise VlmError("VLM base URL missing: set SILOG_VLM_BASE_URL (or OPENAI_BASE_URL)")
        if not self.base_url.startswith(("http://", "https://")):
            raise VlmError(f"VLM base URL must start with http:// or https://: {self.base_url!r}")
        if not self.model:
            raise VlmError("VLM model missing: set SILOG_VLM_MODEL")
        if self.timeout_s <= 0 or self.retries < 0 or self.concurrency < 1:
            raise VlmError("timeout_s must be > 0, retries >= 0 and concurrency >= 1")
        if self.max_image_width < 1 or self.backoff_s < 0:
            raise VlmError("max_image_width must be >= 1 and backoff_s >= 0")
        object.__setattr__(self, "base_url", self.base_url.rstrip("/"))
        if self.cache_dir is not None:
            object.__setattr__(self, "cache_dir", Path(self.cache_dir))

    @classmethod
    def from_env(cls, **overrides: Any) -> VlmConfig:
        """Base URL, model and key from the environment; keyword overrides win over it."""
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise VlmError(f"unknown VLM settings: {', '.join(sorted(unknown))}")
        env = os.environ
        settings: dict[str, Any] = {
            "base_url": env.get("SILOG_VLM_BASE_URL") or env.get("OPENAI_BASE_URL") or "",
            "model": env.get("SILOG_VLM_MODEL") or "",
            "api_key": env.get("SILOG_VLM_API_KEY") or env.get("OPENAI_API_KEY") or "",
        }
        settings.update(overrides)
        return cls(**settings)
