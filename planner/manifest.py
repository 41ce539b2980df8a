"""The typed schema of a checkpoint's ``checkpoint.json`` and of ``train_state.json``.

Both are JSON a user (or a disk) can change, and both feed code that allocates tensors or
loops by their numbers: ``n_heads=0`` would divide by zero, ``d_model=2**40`` ask for petabytes,
``guidance_scale=NaN`` plan NaN trajectories with exit 0. So every field is checked against its
dataclass type and a range before anything is built, and each error is one line
``FILE: FIELD: reason``.

The config dataclasses are checked from their own fields (type hints), so a field added to
``ModelConfig`` or ``TrainConfig`` is checked as well: by its type, and by the default range for
that type unless :data:`_RANGES` names a narrower one. The manifest also carries the SHA-256 of
its own canonical content, so an edited or damaged manifest is detected as such.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from silog.planner.config import COT_VISIBILITY, PRESETS, ModelConfig, SamplingConfig, TrainConfig

FORMAT = "silog-si-planner/1"
KINDS = ("teacher", "distilled")
CUSTOM_PRESET = "custom"
HASH_FIELD = "manifest_sha256"

# Inclusive (low, high) per field; fields not named get the default range of their type.
_RANGES: dict[tuple[str, str], tuple[float, float]] = {
    ("ModelConfig", "d_model"): (1, 8192),
    ("ModelConfig", "n_layers"): (1, 128),
    ("ModelConfig", "n_heads"): (1, 256),
    ("ModelConfig", "ffn_mult"): (1, 64),
    ("ModelConfig", "image_size"): (1, 8192),
    ("ModelConfig", "vision_channels"): (1, 8192),
    ("ModelConfig", "cameras"): (1, 8),  # WOD-E2E has eight
    ("ModelConfig", "observation_frames"): (1, 64),
    ("ModelConfig", "past_steps"): (1, 4096),
    ("ModelConfig", "horizon"): (1, 4096),
    ("ModelConfig", "action_dim"): (1, 64),
    ("ModelConfig", "num_intents"): (1, 4096),
    ("ModelConfig", "intent_hidden"): (1, 16384),
    ("ModelConfig", "memory_tokens"): (1, 4096),
    ("ModelConfig", "memory_clips"): (1, 4096),
    ("ModelConfig", "max_question_tokens"): (1, 65536),
    ("ModelConfig", "max_text_tokens"): (1, 65536),
    ("ModelConfig", "vocab_size"): (1, 1 << 22),
    ("SamplingConfig", "guidance_scale"): (0.0, 100.0),
    ("SamplingConfig", "denoise_steps"): (1, 10_000),
    ("SamplingConfig", "temperature"): (0.0, 10.0),
    ("SamplingConfig", "scene_intent_prior"): (0.0, 100.0),
    ("TrainConfig", "epochs"): (1, 1_000_000),
    ("TrainConfig", "batch_size"): (1, 1 << 20),
    ("TrainConfig", "window_clips"): (1, 4096),
    ("TrainConfig", "lr"): (0.0, 10.0),
    ("TrainConfig", "betas"): (0.0, 0.999999),
    ("TrainConfig", "warmup_fraction"): (0.0, 1.0),
    ("TrainConfig", "cfg_dropout"): (0.0, 1.0),
    ("TrainConfig", "text_token_dropout"): (0.0, 1.0),
    ("TrainConfig", "prev_intent_dropout"): (0.0, 1.0),
    ("TrainConfig", "vision_prestage_steps"): (0, 1_000_000),
    ("TrainConfig", "vqa_fraction"): (0.0, 1.0),
    ("TrainConfig", "val_fraction"): (0.0, 1.0),
}
# A new int field is a count or a size; a new float a weight, rate or fraction: never negative.
_DEFAULT_INT_RANGE = (0, 1 << 31)
_DEFAULT_FLOAT_RANGE = (0.0, 1e9)
# Fields whose value must be one of a few strings.
_CHOICES: dict[tuple[str, str], tuple[str, ...]] = {
    ("ModelConfig", "fm_cot_visibility"): COT_VISIBILITY,
}


class ManifestError(ValueError):
    """``FILE: FIELD: reason``."""

    def __init__(self, path: Path, field: str, reason: str) -> None:
        self.path, self.field, self.reason = path, field, reason
        super().__init__(f"{path}: {field}: {reason}")


@dataclass(frozen=True)
class ManifestContent:
    """A checked manifest: the configs as dataclasses, the rest as validated JSON values."""

    kind: str
    preset: str
    model: ModelConfig
    sampling: SamplingConfig
    train: dict[str, Any]  # TrainConfig's fields (empty for a manifest that has none)
    tokenizer: dict[str, Any]
    stats: dict[str, Any]
    data_hash: str
    weights_sha256: str


def manifest_digest(manifest: Mapping[str, Any]) -> str:
    """SHA-256 of the manifest's canonical JSON, its own hash field left out."""
    body = {k: v for k, v in manifest.items() if k != HASH_FIELD}
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def with_digest(manifest: dict[str, Any]) -> dict[str, Any]:
    return {**manifest, HASH_FIELD: manifest_digest(manifest)}


def parse_manifest_text(path: Path, text: str) -> dict[str, Any]:
    """Strict JSON (no NaN or Infinity literals, no key given twice) as an object."""
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicate_keys, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise ManifestError(
            path, "(document)", f"not JSON: {exc.msg} (line {exc.lineno})"
        ) from None
    except _BadJson as exc:
        raise ManifestError(path, exc.field, exc.reason) from None
    except RecursionError:
        raise ManifestError(path, "(document)", "nested too deeply") from None
    if not isinstance(data, dict):
        raise ManifestError(path, "(document)", f"expected an object, got {_type_name(data)}")
    return data


# Every top-level field a checkpoint.json may hold (planner.checkpoint.save_checkpoint).
FIELDS = frozenset(
    {
        "format",
        "kind",
        "preset",
        "model",
        "sampling",
        "train",
        "tokenizer",
        "stats",
        "data_hash",
        "weights_sha256",
        HASH_FIELD,
    }
)


def validate_manifest(path: Path, manifest: dict[str, Any]) -> ManifestContent:
    """Check every field of a parsed ``checkpoint.json``; raises :class:`ManifestError`."""
    unknown = sorted(set(manifest) - FIELDS)
    if unknown:
        # A damaged key name (manifest_{ha256) must not pass as a manifest without its hash.
        raise ManifestError(path, unknown[0], "is not a field of a checkpoint manifest")
    found = manifest.get("format")
    if found != FORMAT:
        raise ManifestError(path, "format", f"{found!r}, expected {FORMAT!r}")
    kind = _string(path, manifest, "kind", default="teacher")
    if kind not in KINDS:
        raise ManifestError(path, "kind", f"{kind!r} is not one of {', '.join(KINDS)}")
    preset = _string(path, manifest, "preset", default="")
    # "custom": a config built in code rather than taken from a preset (planner.train.train).
    if preset and preset not in (*PRESETS, CUSTOM_PRESET):
        names = ", ".join((*PRESETS, CUSTOM_PRESET))
        raise ManifestError(path, "preset", f"{preset!r} is not one of {names}")
    model = config_from_json(path, "model", ModelConfig, manifest.get("model"))
    if model.d_model % model.n_heads:
        raise ManifestError(
            path, "model.n_heads", f"{model.n_heads} does not divide d_model {model.d_model}"
        )
    if len(model.image_size) != 2:
        raise ManifestError(
            path, "model.image_size", f"must be [height, width], got {list(model.image_size)}"
        )
    if not model.vision_channels:
        raise ManifestError(path, "model.vision_channels", "must not be empty")
    sampling = config_from_json(path, "sampling", SamplingConfig, manifest.get("sampling"))
    train = manifest.get("train", {})
    if not isinstance(train, dict):
        raise ManifestError(path, "train", f"must be an object, got {_type_name(train)}")
    if train:
        config_from_json(path, "train", TrainConfig, train)
    tokenizer = _object(path, manifest, "tokenizer")
    stats = manifest.get("stats", {})
    if not isinstance(stats, dict):
        raise ManifestError(path, "stats", f"must be an object, got {_type_name(stats)}")
    data_hash = _string(path, manifest, "data_hash", default="")
    weights = _string(path, manifest, "weights_sha256")
    if len(weights) != 64 or any(c not in "0123456789abcdef" for c in weights):
        raise ManifestError(path, "weights_sha256", "must be 64 lower-case hex digits")
    _check_digest(path, manifest)
    return ManifestContent(
        kind, preset, model, sampling, train, tokenizer, stats, data_hash, weights
    )


def config_from_json(path: Path, section: str, cls: type, data: object) -> Any:
    """A config dataclass from JSON, every field checked against its type and range."""
    if not isinstance(data, dict):
        raise ManifestError(path, section, f"must be an object, got {_type_name(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ManifestError(path, f"{section}.{unknown[0]}", f"unknown field of {cls.__name__}")
    values: dict[str, Any] = {}
    for name in fields:
        where = f"{section}.{name}"
        if name not in data:
            raise ManifestError(path, where, "missing")
        values[name] = _typed(path, where, (cls.__name__, name), hints[name], data[name])
    return cls(**values)


def _typed(path: Path, where: str, key: tuple[str, str], hint: Any, value: Any) -> Any:
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list):
            raise ManifestError(path, where, f"must be a list, got {_type_name(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = [args[0]] * len(value)
        else:
            items = list(args)
            if len(value) != len(items):
                raise ManifestError(path, where, f"must hold {len(items)} values, got {len(value)}")
        return tuple(
            _typed(path, f"{where}[{i}]", key, item_hint, item)
            for i, (item_hint, item) in enumerate(zip(items, value, strict=True))
        )
    if origin in (typing.Union, types.UnionType):
        raise ManifestError(path, where, "optional fields are not supported by the schema")
    if hint is bool:
        if not isinstance(value, bool):
            raise ManifestError(path, where, f"must be true or false, got {_type_name(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ManifestError(path, where, f"must be an integer, got {_type_name(value)}")
        return _in_range(path, where, value, _RANGES.get(key, _DEFAULT_INT_RANGE))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ManifestError(path, where, f"must be a number, got {_type_name(value)}")
        if not math.isfinite(value):
            raise ManifestError(path, where, f"must be finite, got {value}")
        return float(_in_range(path, where, value, _RANGES.get(key, _DEFAULT_FLOAT_RANGE)))
    if hint is str:
        if not isinstance(value, str):
            raise ManifestError(path, where, f"must be a string, got {_type_name(value)}")
        choices = _CHOICES.get(key)
        if choices is not None and value not in choices:
            raise ManifestError(path, where, f"{value!r} is not one of {', '.join(choices)}")
        return value
    raise ManifestError(path, where, f"the schema has no rule for type {hint!r}")


def _in_range(path: Path, where: str, value: float, bounds: tuple[float, float]) -> float:
    low, high = bounds
    if not low <= value <= high:
        raise ManifestError(path, where, f"must be in [{low:g}, {high:g}], got {value:g}")
    return value


def _check_digest(path: Path, manifest: dict[str, Any]) -> None:
    stored = manifest.get(HASH_FIELD)
    if stored is None:
        return  # written before manifests carried their hash; every field was checked above
    if stored != manifest_digest(manifest):
        raise ManifestError(
            path,
            HASH_FIELD,
            "does not match the manifest's content (edited or damaged); retrain, or restore "
            "the file as training wrote it",
        )


# ------------------------------------------------------------------------------------------------
# train_state.json


@dataclass(frozen=True)
class TrainState:
    param_groups: list[dict[str, Any]]
    optimizer_scalars: dict[str, dict[str, Any]]
    scheduler: dict[str, Any]
    progress: dict[str, Any]  # epochs_done (int >= 0) and history (a list of epoch reports)
    rng: dict[str, Any]


_EPOCH_FIELDS = {"epoch": int, "train": dict, "val": dict, "seconds": float}


def validate_train_state(path: Path, payload: object) -> TrainState:
    """Check ``train_state.json`` before any of it reaches the optimizer or the loop."""
    if not isinstance(payload, dict):
        raise ManifestError(path, "(document)", f"expected an object, got {_type_name(payload)}")
    param_groups = payload.get("param_groups")
    if not isinstance(param_groups, list) or not all(isinstance(g, dict) for g in param_groups):
        raise ManifestError(path, "param_groups", _missing_or(param_groups, "a list of objects"))
    scalars = _object(path, payload, "optimizer_scalars")
    for param_id, values in scalars.items():
        if not param_id.isdigit() or not isinstance(values, dict):
            raise ManifestError(
                path, f"optimizer_scalars.{param_id}", "must be a parameter number -> object"
            )
    scheduler = _object(path, payload, "scheduler")
    progress = _object(path, payload, "progress")
    done = progress.get("epochs_done")
    if isinstance(done, bool) or not isinstance(done, int) or done < 0:
        raise ManifestError(path, "progress.epochs_done", _missing_or(done, "an integer >= 0"))
    history = progress.get("history")
    if not isinstance(history, list):
        raise ManifestError(path, "progress.history", _missing_or(history, "a list"))
    for number, entry in enumerate(history):
        where = f"progress.history[{number}]"
        if not isinstance(entry, dict):
            raise ManifestError(path, where, f"must be an object, got {_type_name(entry)}")
        for name, kind in _EPOCH_FIELDS.items():
            value = entry.get(name)
            ok = (
                isinstance(value, int | float) and not isinstance(value, bool)
                if kind is float
                else isinstance(value, kind) and not isinstance(value, bool)
            )
            if not ok:
                raise ManifestError(path, f"{where}.{name}", _missing_or(value, kind.__name__))
    rng = _object(path, payload, "rng")
    return TrainState(param_groups, scalars, scheduler, progress, rng)


# ------------------------------------------------------------------------------------------------
# helpers


def _string(path: Path, data: dict[str, Any], name: str, default: str | None = None) -> str:
    value = data.get(name, default)
    if not isinstance(value, str):
        raise ManifestError(path, name, _missing_or(value, "a string"))
    return value


def _object(path: Path, data: dict[str, Any], name: str) -> dict[str, Any]:
    value = data.get(name)
    if not isinstance(value, dict):
        raise ManifestError(path, name, _missing_or(value, "an object"))
    return value


def _missing_or(value: object, expected: str) -> str:
    return "missing" if value is None else f"must be {expected}, got {_type_name(value)}"


def _type_name(value: object) -> str:
    if value is None:
        return "null"
    names = {dict: "an object", list: "a list", bool: "a boolean", str: "a string"}
    if type(value) in names:
        return names[type(value)]
    return f"the number {value!r}" if isinstance(value, int | float) else type(value).__name__


class _BadJson(ValueError):
    def __init__(self, field: str, reason: str) -> None:
        self.field, self.reason = field, reason
        super().__init__(f"{field}: {reason}")


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise _BadJson(key, "key given twice")
        result[key] = value
    return result


def _no_constant(name: str) -> float:
    raise _BadJson("(document)", f"{name} is not a JSON number")
