"""The released side files of a split, read and checked before any log is written.

``val_sequence_name_to_scenario_cluster.json`` maps each sequence id to its scenario cluster
(a string, or ``{"scenario_cluster": string}`` as the synthetic generator writes it);
``test_sequence_frames_for_submission.json`` maps each sequence id to the index of the frame a
submission predicts from. A value of another type is an error naming file, key and reason
(``FILE: KEY: reason``), never a traceback halfway through a conversion.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SCENARIO_CLUSTERS_FILE = "val_sequence_name_to_scenario_cluster.json"
SUBMISSION_FRAMES_FILE = "test_sequence_frames_for_submission.json"


class SideFileError(ValueError):
    """A side file that cannot be used: ``FILE: KEY: reason``."""

    def __init__(self, path: Path, key: str | None, reason: str) -> None:
        self.path, self.key, self.reason = path, key, reason
        super().__init__(f"{path}: {key}: {reason}" if key is not None else f"{path}: {reason}")


@dataclass(frozen=True)
class SideFiles:
    scenario_clusters: dict[str, str] = field(default_factory=dict)
    submission_frames: dict[str, int] = field(default_factory=dict)


def read_side_files(
    shards: list[Path], scenario_clusters: Path | None, submission_frames: Path | None
) -> SideFiles:
    """Side files given explicitly, else found beside the shards (either may be absent)."""
    folders = sorted({p.parent for p in shards})

    def locate(explicit: Path | None, file_name: str) -> Path | None:
        if explicit is not None:
            return explicit
        return next((d / file_name for d in folders if (d / file_name).is_file()), None)

    clusters_path = locate(scenario_clusters, SCENARIO_CLUSTERS_FILE)
    frames_path = locate(submission_frames, SUBMISSION_FRAMES_FILE)
    return SideFiles(
        scenario_clusters=_clusters(clusters_path) if clusters_path else {},
        submission_frames=_submission_frames(frames_path) if frames_path else {},
    )


def _clusters(path: Path) -> dict[str, str]:
    clusters: dict[str, str] = {}
    for key, value in _read_object(path).items():
        if isinstance(value, dict) and "scenario_cluster" in value:
            value = value["scenario_cluster"]
        if not isinstance(value, str):
            raise SideFileError(
                path,
                key,
                'a scenario cluster must be a string or {"scenario_cluster": string}, '
                f"got {_type_name(value)}",
            )
        clusters[key] = value
    return clusters


def _submission_frames(path: Path) -> dict[str, int]:
    frames: dict[str, int] = {}
    for key, value in _read_object(path).items():
        # bool is an int to Python; `true` is not a frame index.
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 100_000:
            raise SideFileError(
                path, key, f"a submission frame index must be an integer >= 0, got {value!r}"
            )
        frames[key] = value
    return frames


def _read_object(path: Path) -> dict[str, Any]:
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise SideFileError(path, None, f"cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise SideFileError(path, None, f"not UTF-8 (byte {exc.start})") from exc
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise SideFileError(path, None, f"not JSON: {exc.msg} (line {exc.lineno})") from exc
    except RecursionError:
        raise SideFileError(path, None, "nested too deeply") from None
    except _DuplicateKey as exc:
        raise SideFileError(path, exc.key, "key given twice") from None
    if not isinstance(data, dict):
        raise SideFileError(path, None, "expected a JSON object keyed by sequence id")
    for key in data:
        if not key or any("\ud800" <= c <= "\udfff" for c in key):
            raise SideFileError(path, repr(key), "not a sequence id")
    return data


class _DuplicateKey(ValueError):
    def __init__(self, key: str) -> None:
        self.key = key
        super().__init__(key)


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise _DuplicateKey(key)
        result[key] = value
    return result


def _type_name(value: object) -> str:
    names = {dict: "an object", list: "a list", bool: "a boolean", type(None): "null"}
    return names.get(type(value), f"a {type(value).__name__}")
