"""WOD-E2E challenge submissions, written and read without TensorFlow or generated code.

The messages of ``end_to_end_driving_submission.proto`` are built as descriptors from their field
table, like the frame subset in :mod:`silog.converters.wod.codec`: numbers, types and packing
exactly as the public proto declares them, so the bytes are what the official classes would write.

A submission is a folder of shards, each a raw serialized ``E2EDChallengeSubmission`` (no
TFRecord framing) carrying all the metadata fields and a part of the predictions, named
``<name>.binproto-00000-of-0000N`` as the tutorial and other submitters do, plus
``<name>.tar.gz`` of the shards, the file to upload.
"""

from __future__ import annotations

import enum
import io
import os
import re
import tarfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2, message

from silog.converters.wod.codec import OPT, REP, EnumRow, FieldRow, build_message_classes
from silog.logformat.frames import split_frame_name
from silog.logformat.trajectory import FUTURE_STEPS

_F = descriptor_pb2.FieldDescriptorProto

DEFAULT_NAME = "mysubmission"

SUBMISSION_FIELD_TABLES: dict[str, list[FieldRow]] = {
    "TrajectoryPrediction": [
        (1, "pos_x", _F.TYPE_FLOAT, REP, "", True),
        (2, "pos_y", _F.TYPE_FLOAT, REP, "", True),
    ],
    "FrameTrajectoryPredictions": [
        (1, "frame_name", _F.TYPE_STRING, OPT, "", False),
        (2, "trajectory", _F.TYPE_MESSAGE, OPT, "TrajectoryPrediction", False),
    ],
    "E2EDChallengeSubmission": [
        (1, "predictions", _F.TYPE_MESSAGE, REP, "FrameTrajectoryPredictions", False),
        (
            2,
            "submission_type",
            _F.TYPE_ENUM,
            OPT,
            "E2EDChallengeSubmission.SubmissionType",
            False,
        ),
        (3, "account_name", _F.TYPE_STRING, OPT, "", False),
        (4, "unique_method_name", _F.TYPE_STRING, OPT, "", False),
        (5, "authors", _F.TYPE_STRING, REP, "", False),
        (6, "affiliation", _F.TYPE_STRING, OPT, "", False),
        (7, "description", _F.TYPE_STRING, OPT, "", False),
        (8, "method_link", _F.TYPE_STRING, OPT, "", False),
        (11, "uses_public_model_pretraining", _F.TYPE_BOOL, OPT, "", False),
        (12, "num_model_parameters", _F.TYPE_STRING, OPT, "", False),
        (13, "public_model_names", _F.TYPE_STRING, REP, "", False),
    ],
}
SUBMISSION_ENUMS: dict[str, dict[str, list[EnumRow]]] = {
    "E2EDChallengeSubmission": {"SubmissionType": [("UNKNOWN", 0), ("E2ED_SUBMISSION", 1)]}
}

_NAME = re.compile(r"[A-Za-z0-9_.-]+")


class SubmissionType(enum.IntEnum):
    UNKNOWN = 0
    E2ED_SUBMISSION = 1


class SubmissionError(ValueError):
    """A submission that cannot be written or read."""


class SubmissionMetadataError(SubmissionError):
    """Required metadata fields are missing."""

    def __init__(self, missing: list[str]) -> None:
        self.missing = missing
        super().__init__(f"required submission metadata missing: {', '.join(missing)}")


class PredictionValueError(SubmissionError):
    """A prediction that is not 20 finite waypoints of a named frame."""


class SubmissionFormatError(SubmissionError):
    """Bytes or files that are not an ``E2EDChallengeSubmission`` shard set."""


@cache
def message_classes() -> dict[str, type[message.Message]]:
    """The submission message classes (private descriptor pool), by message name."""
    return build_message_classes(
        SUBMISSION_FIELD_TABLES,
        file_name="silog_wod_submission.proto",
        enums=SUBMISSION_ENUMS,
    )


@dataclass(frozen=True)
class SubmissionMetadata:
    """The fields every shard carries besides its predictions."""

    account_name: str = ""
    unique_method_name: str = ""
    authors: tuple[str, ...] = ()
    affiliation: str = ""
    description: str = ""
    method_link: str = ""
    uses_public_model_pretraining: bool | None = None  # required; None: not stated
    num_model_parameters: str = ""  # required, e.g. "200K"
    public_model_names: tuple[str, ...] = ()
    submission_type: SubmissionType = SubmissionType.E2ED_SUBMISSION

    def missing_required(self) -> list[str]:
        """Names of the fields a valid submission needs but this one lacks."""
        missing = []
        if self.submission_type != SubmissionType.E2ED_SUBMISSION:
            missing.append("submission_type (must be E2ED_SUBMISSION)")
        if self.uses_public_model_pretraining is None:
            missing.append("uses_public_model_pretraining")
        if not self.num_model_parameters.strip():
            missing.append("num_model_parameters")
        return missing

    def to_json(self) -> dict[str, Any]:
        return {
            "submission_type": self.submission_type.name,
            "account_name": self.account_name,
            "unique_method_name": self.unique_method_name,
            "authors": list(self.authors),
            "affiliation": self.affiliation,
            "description": self.description,
            "method_link": self.method_link,
            "uses_public_model_pretraining": self.uses_public_model_pretraining,
            "num_model_parameters": self.num_model_parameters,
            "public_model_names": list(self.public_model_names),
        }


@dataclass(frozen=True, eq=False)
class FramePrediction:
    """One frame's predicted trajectory: 20 waypoints in its ego frame, stored as float32."""

    frame_name: str
    pos_x: np.ndarray
    pos_y: np.ndarray

    def __post_init__(self) -> None:
        # The wire type is float32: values are compared and written at that precision.
        object.__setattr__(self, "pos_x", np.ascontiguousarray(self.pos_x, dtype=np.float32))
        object.__setattr__(self, "pos_y", np.ascontiguousarray(self.pos_y, dtype=np.float32))

    def same_as(self, other: FramePrediction) -> bool:
        """Same frame and bit-identical float32 waypoints."""
        return (
            self.frame_name == other.frame_name
            and self.pos_x.tobytes() == other.pos_x.tobytes()
            and self.pos_y.tobytes() == other.pos_y.tobytes()
        )


@dataclass(frozen=True, eq=False)
class Submission:
    """A submission read back: the metadata all its shards share and every prediction."""

    metadata: SubmissionMetadata
    predictions: tuple[FramePrediction, ...]
    shards: tuple[str, ...]  # where each shard was read from, in reading order


@dataclass(frozen=True)
class WrittenSubmission:
    shards: list[Path]
    archive: Path
    predictions: int
    removed_stale: list[Path] = field(default_factory=list)  # older shards of the same name


def check_prediction(prediction: FramePrediction) -> None:
    """Raises :class:`PredictionValueError` unless the prediction can be submitted."""
    name = prediction.frame_name
    try:
        split_frame_name(name)
    except ValueError as exc:
        raise PredictionValueError(str(exc)) from None
    for axis, values in (("pos_x", prediction.pos_x), ("pos_y", prediction.pos_y)):
        if values.shape != (FUTURE_STEPS,):
            raise PredictionValueError(
                f"frame {name}: {axis} has {values.size} values, expected {FUTURE_STEPS}"
            )
        if not np.isfinite(values).all():
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise PredictionValueError(
                f"frame {name}: {axis}[{bad}] is {values[bad]} (not finite at float32)"
            )


def encode_submission(
    predictions: Sequence[FramePrediction], metadata: SubmissionMetadata
) -> bytes:
    """One serialized ``E2EDChallengeSubmission`` (one shard)."""
    proto = message_classes()["E2EDChallengeSubmission"]()
    for prediction in predictions:
        entry = proto.predictions.add()
        entry.frame_name = prediction.frame_name
        entry.trajectory.pos_x.extend(prediction.pos_x.tolist())
        entry.trajectory.pos_y.extend(prediction.pos_y.tolist())
    proto.submission_type = int(metadata.submission_type)
    # Empty optional strings are left unset, as a submitter who never assigned them would.
    for name in ("account_name", "unique_method_name", "affiliation", "description"):
        if value := getattr(metadata, name):
            setattr(proto, name, value)
    if metadata.method_link:
        proto.method_link = metadata.method_link
    if metadata.uses_public_model_pretraining is not None:
        proto.uses_public_model_pretraining = metadata.uses_public_model_pretraining
    if metadata.num_model_parameters:
        proto.num_model_parameters = metadata.num_model_parameters
    proto.authors.extend(metadata.authors)
    proto.public_model_names.extend(metadata.public_model_names)
    return proto.SerializeToString()


def decode_submission(
    data: bytes, source: str = "<bytes>"
) -> tuple[SubmissionMetadata, list[FramePrediction]]:
    """Parse one shard. Raises :class:`SubmissionFormatError`."""
    proto = message_classes()["E2EDChallengeSubmission"]()
    try:
        proto.ParseFromString(data)
    except message.DecodeError as exc:
        raise SubmissionFormatError(f"{source}: not an E2EDChallengeSubmission: {exc}") from exc
    metadata = SubmissionMetadata(
        account_name=proto.account_name,
        unique_method_name=proto.unique_method_name,
        authors=tuple(proto.authors),
        affiliation=proto.affiliation,
        description=proto.description,
        method_link=proto.method_link,
        uses_public_model_pretraining=(
            proto.uses_public_model_pretraining
            if proto.HasField("uses_public_model_pretraining")
            else None
        ),
        num_model_parameters=proto.num_model_parameters,
        public_model_names=tuple(proto.public_model_names),
        submission_type=SubmissionType(proto.submission_type),
    )
    predictions = [
        FramePrediction(
            entry.frame_name,
            np.array(entry.trajectory.pos_x, dtype=np.float32),
            np.array(entry.trajectory.pos_y, dtype=np.float32),
        )
        for entry in proto.predictions
    ]
    return metadata, predictions


def shard_names(name: str, count: int) -> list[str]:
    return [f"{name}.binproto-{i:05d}-of-{count:05d}" for i in range(count)]


def archive_name(name: str) -> str:
    return f"{name}.tar.gz"


def write_submission(
    out_dir: Path,
    predictions: Sequence[FramePrediction],
    metadata: SubmissionMetadata,
    *,
    name: str = DEFAULT_NAME,
    shards: int = 1,
) -> WrittenSubmission:
    """Write the shards and the archive under ``out_dir``, each atomically.

    Predictions are sorted by frame name and split into ``shards`` contiguous parts of nearly
    equal size; every shard carries all the metadata. Shards of an earlier submission of the
    same ``name`` with another shard count are removed, so the folder holds one submission.
    """
    if not _NAME.fullmatch(name):
        raise SubmissionError(f"submission name {name!r}: use letters, digits, '_', '-', '.'")
    missing = metadata.missing_required()
    if missing:
        raise SubmissionMetadataError(missing)
    if not predictions:
        raise SubmissionError("no predictions to submit")
    if not 1 <= shards <= len(predictions):
        raise SubmissionError(
            f"{shards} shards for {len(predictions)} predictions: need 1 to {len(predictions)}"
        )
    ordered = sorted(predictions, key=lambda p: p.frame_name)
    seen: set[str] = set()
    for prediction in ordered:
        check_prediction(prediction)
        if prediction.frame_name in seen:
            raise PredictionValueError(f"frame {prediction.frame_name}: predicted twice")
        seen.add(prediction.frame_name)

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / n for n in shard_names(name, shards)]
    bounds = np.linspace(0, len(ordered), shards + 1).round().astype(int)
    for path, start, end in zip(paths, bounds[:-1], bounds[1:], strict=True):
        _write_atomic(path, encode_submission(ordered[start:end], metadata))
    shard_pattern = re.compile(rf"{re.escape(name)}\.binproto-\d{{5}}-of-\d{{5}}")
    stale = [p for p in out_dir.iterdir() if shard_pattern.fullmatch(p.name) and p not in paths]
    for path in stale:
        path.unlink(missing_ok=True)
    archive = out_dir / archive_name(name)
    _write_atomic(archive, _tar_gz(paths))
    return WrittenSubmission(paths, archive, len(ordered), sorted(stale))


def _tar_gz(paths: list[Path]) -> bytes:
    """The shards, flat, without the writer's user and group names."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as archive:
        for path in paths:
            info = archive.gettarinfo(str(path), arcname=path.name)
            info.uid = info.gid = 0
            info.uname = info.gname = ""
            with open(path, "rb") as stream:
                archive.addfile(info, stream)
    return buffer.getvalue()


def _write_atomic(path: Path, data: bytes) -> None:
    temp = path.with_name(f".{path.name}.partial")
    try:
        with open(temp, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temp, path)
    finally:
        temp.unlink(missing_ok=True)


def read_submission(paths: Iterable[Path]) -> Submission:
    """Read shards back: shard files, folders of shards, or ``.tar.gz`` archives of them.

    All shards must carry the same metadata (the server reads it from any of them). Raises
    :class:`SubmissionFormatError`.
    """
    blobs: list[tuple[str, bytes]] = []
    for path in paths:
        path = Path(path)
        if path.is_dir():
            found = sorted(p for p in path.glob("*.binproto-*") if not p.name.startswith("."))
            if not found:
                raise SubmissionFormatError(f"{path}: no *.binproto-* shards")
            blobs.extend((str(p), p.read_bytes()) for p in found)
        elif path.name.endswith((".tar.gz", ".tgz")):
            blobs.extend(_archive_members(path))
        else:
            blobs.append((str(path), path.read_bytes()))
    if not blobs:
        raise SubmissionFormatError("no submission shards given")
    metadata: SubmissionMetadata | None = None
    predictions: list[FramePrediction] = []
    for source, data in blobs:
        shard_metadata, shard_predictions = decode_submission(data, source)
        if metadata is None:
            metadata = shard_metadata
        elif shard_metadata != metadata:
            raise SubmissionFormatError(
                f"{source}: metadata differs from {blobs[0][0]}'s "
                f"({shard_metadata.to_json()} vs {metadata.to_json()})"
            )
        predictions.extend(shard_predictions)
    assert metadata is not None
    return Submission(metadata, tuple(predictions), tuple(source for source, _ in blobs))


def _archive_members(path: Path) -> list[tuple[str, bytes]]:
    try:
        with tarfile.open(path, mode="r:gz") as archive:
            members = []
            for member in sorted(archive.getmembers(), key=lambda m: m.name):
                if not member.isfile():
                    continue
                stream = archive.extractfile(member)
                assert stream is not None
                members.append((f"{path}:{member.name}", stream.read()))
    except (tarfile.TarError, OSError, EOFError) as exc:
        raise SubmissionFormatError(f"{path}: not a readable .tar.gz: {exc}") from exc
    if not members:
        raise SubmissionFormatError(f"{path}: the archive holds no files")
    return members


def verify_submission(
    written: WrittenSubmission,
    predictions: Sequence[FramePrediction],
    metadata: SubmissionMetadata,
) -> list[str]:
    """Read every shard, then the archive, back and compare them with what was meant to be
    written: the metadata of every shard, the frame names, and the waypoints bit for bit at
    float32. Returns the differences found (empty: the files are right)."""
    problems: list[str] = []
    expected = {p.frame_name: p for p in predictions}
    for label, sources in (("shards", written.shards), ("archive", [written.archive])):
        try:
            submission = read_submission(sources)
        except (SubmissionError, OSError) as exc:
            problems.append(f"{label}: {exc}")
            continue
        if submission.metadata != metadata:
            problems.append(f"{label}: metadata {submission.metadata.to_json()} was written")
        problems.extend(f"{label}: {p}" for p in _compare(submission.predictions, expected))
    return problems


def _compare(read: Sequence[FramePrediction], expected: dict[str, FramePrediction]) -> list[str]:
    problems = []
    names = [p.frame_name for p in read]
    if len(set(names)) != len(names):
        problems.append(f"{len(names) - len(set(names))} frames appear twice")
    absent = sorted(expected.keys() - set(names))
    extra = sorted(set(names) - expected.keys())
    if absent:
        problems.append(f"frames not read back: {', '.join(absent)}")
    if extra:
        problems.append(f"frames not meant to be there: {', '.join(extra)}")
    differing = sorted(
        p.frame_name
        for p in read
        if p.frame_name in expected and not p.same_as(expected[p.frame_name])
    )
    if differing:
        problems.append(f"waypoints differ at float32: {', '.join(differing)}")
    return problems
