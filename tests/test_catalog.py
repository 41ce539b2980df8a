from pathlib import Path

import pytest

from silog.converters.wod.catalog import catalog_split, find_shards
from silog.converters.wod.issues import IssueKind, StrictModeError
from silog.converters.wod.tfrecord import encode_record
from tests.wod_builders import sequence_frames, write_shards

A, B, C = "a" * 32, "b" * 32, "c" * 32


def test_groups_frames_shuffled_across_shards(tmp_path: Path) -> None:
    frames = sequence_frames(A, 12) + sequence_frames(B, 9, start=8) + sequence_frames(C, 1)
    shards = write_shards(tmp_path, frames, shards=4)
    catalog = catalog_split(shards)
    assert list(catalog.sequences) == [A, B, C]
    assert [r.index for r in catalog.sequences[A]] == list(range(12))
    assert [r.index for r in catalog.sequences[B]] == list(range(8, 17))
    # Frames of one sequence really come from several shards, out of order within each.
    assert len({r.shard for r in catalog.sequences[A]}) > 1
    # Every sequence starts at frame 000, so B's first eight frames are reported lost.
    assert [(i.kind, i.frame) for i in catalog.issues] == [(IssueKind.MISSING_FRAMES, B)]
    assert catalog.frame_count() == 22


def test_find_shards_takes_files_and_directories(tmp_path: Path) -> None:
    shards = write_shards(tmp_path / "split", sequence_frames(A, 3), shards=2)
    (tmp_path / "split" / "notes.txt").write_text("not a shard")
    assert find_shards([tmp_path / "split"]) == shards
    assert find_shards([shards[1], tmp_path / "split"]) == [shards[1], shards[0]]
    with pytest.raises(FileNotFoundError):
        find_shards([tmp_path / "missing"])


def test_duplicates_and_gaps_are_reported(tmp_path: Path) -> None:
    frames = sequence_frames(A, 6)
    shards = write_shards(tmp_path, [*frames[:2], *frames[3:], frames[4]], shards=2)
    catalog = catalog_split(shards)
    assert [r.index for r in catalog.sequences[A]] == [0, 1, 3, 4, 5]
    kinds = sorted(i.kind for i in catalog.issues)
    assert kinds == [IssueKind.DUPLICATE_FRAME, IssueKind.MISSING_FRAMES]
    duplicate = next(i for i in catalog.issues if i.kind is IssueKind.DUPLICATE_FRAME)
    assert duplicate.frame == f"{A}-004" and duplicate.offset is not None
    assert "2" in next(i for i in catalog.issues if i.kind is IssueKind.MISSING_FRAMES).message


def test_non_frame_record_and_truncation(tmp_path: Path) -> None:
    good = write_shards(tmp_path, sequence_frames(A, 4), shards=1)[0]
    data = good.read_bytes()
    good.write_bytes(encode_record(b"\x0a\x03abc") + data[:-10])
    catalog = catalog_split([good])
    kinds = [i.kind for i in catalog.issues]
    assert IssueKind.NOT_A_FRAME in kinds and IssueKind.TRUNCATED in kinds
    assert all(str(good) in str(i) for i in catalog.issues)
    assert len(catalog.sequences[A]) == 3  # the truncated last record is lost, the rest kept


def test_strict_mode_raises_on_the_first_issue(tmp_path: Path) -> None:
    shard = write_shards(tmp_path, sequence_frames(A, 2), shards=1)[0]
    shard.write_bytes(shard.read_bytes()[:-3])
    with pytest.raises(StrictModeError) as info:
        catalog_split([shard], strict=True)
    assert info.value.issue.kind is IssueKind.TRUNCATED
