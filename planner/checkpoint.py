"""Checkpoints: ``model.safetensors`` (weights and buffers) beside ``checkpoint.json`` (config,
tokenizer, training statistics, data hash). Nothing is ever unpickled: safetensors holds only
tensors, everything else is JSON, so loading a checkpoint cannot run code.

A training run also keeps ``train_state.safetensors`` + ``train_state.json`` (optimizer moments,
RNG states, progress) so ``silog train`` resumes where a killed run stopped.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from silog.planner.config import SamplingConfig, to_json
from silog.planner.intent_embedding import DistilledIntentEmbedder
from silog.planner.manifest import (
    FORMAT,
    ManifestContent,
    ManifestError,
    TrainState,
    parse_manifest_text,
    validate_manifest,
    validate_train_state,
    with_digest,
)
from silog.planner.model import SIPlanner
from silog.planner.tokenizer import TokenizerError, WordTokenizer

__all__ = ["FORMAT", "MANIFEST", "WEIGHTS", "Checkpoint", "CheckpointError", "load_checkpoint"]

WEIGHTS = "model.safetensors"
MANIFEST = "checkpoint.json"


class CheckpointError(Exception):
    """A checkpoint that cannot be loaded: missing, corrupt, or not matching its config.
    Manifest and training-state errors read ``FILE: FIELD: reason``."""


@dataclass
class Checkpoint:
    model: SIPlanner
    tokenizer: WordTokenizer
    sampling: SamplingConfig
    path: Path
    sha256: str
    kind: str  # "teacher" or "distilled"
    stats: dict[str, Any] = field(default_factory=dict)
    data_hash: str = ""
    train_config: dict[str, Any] = field(default_factory=dict)
    preset: str = ""

    @property
    def distilled(self) -> bool:
        return self.kind == "distilled"


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    with open(tmp, "wb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, path)


def _atomic_save_tensors(path: Path, tensors: dict[str, torch.Tensor]) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp))
    os.replace(tmp, path)


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_checkpoint(
    directory: Path,
    model: SIPlanner,
    tokenizer: WordTokenizer,
    sampling: SamplingConfig,
    *,
    kind: str,
    stats: dict[str, Any],
    data_hash: str,
    train_config: dict[str, Any],
    preset: str,
) -> str:
    """Write the checkpoint (weights first, then the manifest naming their hash); returns it."""
    directory.mkdir(parents=True, exist_ok=True)
    weights = directory / WEIGHTS
    _atomic_save_tensors(weights, model.state_dict())
    digest = file_sha256(weights)
    manifest = {
        "format": FORMAT,
        "kind": kind,
        "preset": preset,
        "model": to_json(model.config),
        "sampling": to_json(sampling),
        "train": train_config,
        "tokenizer": tokenizer.to_json(),
        "stats": stats,
        "data_hash": data_hash,
        "weights_sha256": digest,
    }
    # The manifest names its own hash too, so an edited or damaged manifest is detected.
    text = json.dumps(with_digest(manifest), indent=1, allow_nan=False)
    _atomic_write_bytes(directory / MANIFEST, text.encode())
    return digest


def checkpoint_directory(path: Path) -> Path:
    """Accept the directory or either of its two files."""
    return path.parent if path.name in (WEIGHTS, MANIFEST) else path


def load_checkpoint(path: Path, device: str | torch.device = "cpu") -> Checkpoint:
    directory = checkpoint_directory(Path(path))
    manifest_path = directory / MANIFEST
    weights = directory / WEIGHTS
    if not manifest_path.is_file() or not weights.is_file():
        raise CheckpointError(
            f"{directory}: not a planner checkpoint (needs {MANIFEST} and {WEIGHTS})"
        )
    content = read_manifest(manifest_path)
    digest = file_sha256(weights)
    if digest != content.weights_sha256:
        raise CheckpointError(
            f"{weights}: content hash {digest[:12]} does not match the manifest's "
            f"{content.weights_sha256[:12]} (corrupt or replaced weights)"
        )
    config, sampling = content.model, content.sampling
    try:
        tokenizer = WordTokenizer.from_json(content.tokenizer)
        config.validate()
    except (TypeError, ValueError, TokenizerError) as exc:
        raise CheckpointError(f"{manifest_path}: bad configuration: {exc}") from exc
    if config.vocab_size != tokenizer.vocab_size:
        raise CheckpointError(
            f"{manifest_path}: model vocabulary {config.vocab_size} != tokenizer's "
            f"{tokenizer.vocab_size}"
        )
    model = SIPlanner(config)
    kind = content.kind
    if kind == "distilled":
        model.distilled_embedder = DistilledIntentEmbedder(
            config.num_intents, config.intent_hidden, config.d_model
        )
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{weights}: unreadable weights ({exc})") from exc
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    wrong = sorted(k for k in expected if k in tensors and tensors[k].shape != expected[k].shape)
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"{weights}: weights do not match the config: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}, wrong shape {wrong[:5]}"
        )
    model.load_state_dict(tensors)
    model.to(device).eval()
    return Checkpoint(
        model=model,
        tokenizer=tokenizer,
        sampling=sampling,
        path=directory,
        sha256=digest,
        kind=kind,
        stats=content.stats,
        data_hash=content.data_hash,
        train_config=content.train,
        preset=content.preset,
    )


def read_manifest(manifest_path: Path) -> ManifestContent:
    """``checkpoint.json`` parsed and checked against its schema."""
    try:
        text = manifest_path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise CheckpointError(f"{manifest_path}: unreadable manifest ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise CheckpointError(f"{manifest_path}: not UTF-8 (byte {exc.start})") from None
    try:
        return validate_manifest(manifest_path, parse_manifest_text(manifest_path, text))
    except ManifestError as exc:
        raise CheckpointError(str(exc)) from None


# ------------------------------------------------------------------------------------------------
# resumable training state

STATE_TENSORS = "train_state.safetensors"
STATE_JSON = "train_state.json"


def save_train_state(
    directory: Path,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    progress: dict[str, Any],
    rng: dict[str, Any],
) -> None:
    """Optimizer moments as tensors, everything else as JSON; the JSON is written last, so a
    state whose JSON exists is complete."""
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for param_id, entries in state["state"].items():
        for key, value in entries.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer.{param_id}.{key}"] = value
            else:
                scalars.setdefault(str(param_id), {})[key] = value
    tensors["rng.torch"] = torch.get_rng_state()
    _atomic_save_tensors(directory / STATE_TENSORS, tensors)
    payload = {
        "param_groups": state["param_groups"],
        "optimizer_scalars": scalars,
        "scheduler": {k: v for k, v in scheduler.state_dict().items() if k != "_anneal_func"},
        "progress": progress,
        "rng": rng,
    }
    _atomic_write_bytes(directory / STATE_JSON, json.dumps(payload).encode())


def load_train_state(
    directory: Path,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """Restore optimizer and scheduler; returns (progress, rng) or None without a saved state."""
    json_path = directory / STATE_JSON
    if not json_path.is_file():
        return None
    state = read_train_state(directory)
    try:
        tensors = load_file(str(directory / STATE_TENSORS))
    except (OSError, SafetensorError) as exc:
        raise CheckpointError(
            f"{directory / STATE_TENSORS}: unreadable training state ({exc}); use a new --out"
        ) from exc
    entries: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        if name.startswith("optimizer."):
            parts = name.split(".", 2)
            if len(parts) != 3 or not parts[1].isdigit():
                raise CheckpointError(
                    f"{directory / STATE_TENSORS}: {name}: not an optimizer.<param>.<key> "
                    "tensor; use a new --out"
                )
            entries.setdefault(int(parts[1]), {})[parts[2]] = value
    if "rng.torch" not in tensors:
        raise CheckpointError(f"{directory / STATE_TENSORS}: rng.torch: missing; use a new --out")
    for param_id, values in state.optimizer_scalars.items():
        entries.setdefault(int(param_id), {}).update(values)
    try:
        optimizer.load_state_dict({"state": entries, "param_groups": state.param_groups})
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(
            f"{json_path}: param_groups: do not fit this model's optimizer ({exc}); use a new --out"
        ) from None
    scheduler_state = scheduler.state_dict()
    planned = state.scheduler.get("total_steps")
    if planned != scheduler_state.get("total_steps"):
        raise CheckpointError(
            f"{directory}: this run's schedule has {planned} steps, the requested one "
            f"{scheduler_state.get('total_steps')}; resume with the same --epochs, --batch-size "
            "and data, or use a new --out"
        )
    scheduler_state.update(state.scheduler)
    scheduler.load_state_dict(scheduler_state)
    try:
        torch.set_rng_state(tensors["rng.torch"])
    except (RuntimeError, TypeError) as exc:
        raise CheckpointError(
            f"{directory / STATE_TENSORS}: rng.torch: not a generator state ({exc})"
        ) from None
    return state.progress, state.rng


def read_train_state(directory: Path) -> TrainState:
    """``train_state.json`` parsed and checked (a TrainState): ``progress`` with an integer
    ``epochs_done`` and a ``history`` of epoch reports, and the optimizer's and scheduler's
    parts, each as its type. Errors read ``FILE: FIELD: reason``. Use it instead of reading
    the JSON directly wherever training state is resumed."""
    json_path = directory / STATE_JSON
    try:
        text = json_path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CheckpointError(
            f"{json_path}: unreadable training state ({exc}); use a new --out"
        ) from None
    try:
        return validate_train_state(json_path, parse_manifest_text(json_path, text))
    except ManifestError as exc:
        raise CheckpointError(f"{exc}; use a new --out") from None
