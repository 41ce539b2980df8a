"""The JSONL ground truth (one line per frame, sorted by sequence id then frame index) and the
split's side files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import BinaryIO

from silog.logformat.frames import frame_name
from silog.synth.shards import atomic_writer, write_atomic


class GroundTruthWriter:
    """Sequences arrive in generation order; the file is sorted by id, so each sequence's lines
    are spooled as one block and the blocks are copied out in id order at the end."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._spool_path = path.with_name(f".{path.name}.spool")
        self._spool: BinaryIO = open(self._spool_path, "wb")  # noqa: SIM115 - closed in finish/discard
        self._blocks: dict[str, tuple[int, int]] = {}

    def add_sequence(self, sequence_id: str, records: list[dict[str, object]]) -> None:
        block = b"".join(
            json.dumps(record, ensure_ascii=False, separators=(",", ":")).encode() + b"\n"
            for record in records
        )
        self._blocks[sequence_id] = (self._spool.tell(), len(block))
        self._spool.write(block)

    def finish(self) -> Path:
        self._spool.close()
        try:
            with open(self._spool_path, "rb") as source, atomic_writer(self.path) as target:
                for sequence_id in sorted(self._blocks):
                    offset, length = self._blocks[sequence_id]
                    source.seek(offset)
                    target.write(source.read(length))
        finally:
            self.discard()
        return self.path

    def discard(self) -> None:
        self._spool.close()
        self._spool_path.unlink(missing_ok=True)


def write_side_files(
    out_dir: Path, split: str, frames: dict[str, int], clusters: dict[str, str]
) -> list[Path]:
    """``frames`` maps each sequence id to its frame count; ``clusters`` to its scenario cluster."""
    if split == "val":
        path = out_dir / "val_sequence_name_to_scenario_cluster.json"
        content = {sid: {"scenario_cluster": clusters[sid]} for sid in sorted(clusters)}
        write_atomic(path, (json.dumps(content, indent=2) + "\n").encode())
        return [path]
    if split == "test":
        last = {sid: frames[sid] - 1 for sid in sorted(frames)}
        as_json = out_dir / "test_sequence_frames_for_submission.json"
        as_list = out_dir / "test_sequence_frames_for_submission_as_list.txt"
        write_atomic(as_json, (json.dumps(last, indent=2) + "\n").encode())
        write_atomic(as_list, "".join(f"{frame_name(s, i)}\n" for s, i in last.items()).encode())
        return [as_json, as_list]
    return []
