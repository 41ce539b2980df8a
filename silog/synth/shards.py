"""Shuffled shard writing in bounded memory, and atomic file replacement.

Records are appended to one spool file per shard as they are produced; each final shard is then
written by reading its spool in a seeded random order. Only (offset, length) pairs stay in
memory, so a split of any size needs the RAM of one record.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from silog.converters.wod.tfrecord import encode_record


@contextlib.contextmanager
def atomic_writer(path: Path) -> Iterator[BinaryIO]:
    """Write ``path`` through a temporary sibling that replaces it only once complete."""
    temp = path.with_name(f".{path.name}.tmp")
    try:
        with open(temp, "wb") as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temp, path)
    finally:
        temp.unlink(missing_ok=True)


def write_atomic(path: Path, data: bytes) -> None:
    with atomic_writer(path) as stream:
        stream.write(data)


class ShardSpool:
    """Spreads records at random over ``paths`` and writes each shard shuffled."""

    def __init__(self, paths: list[Path], rng: np.random.Generator) -> None:
        self.paths = paths
        self._rng = rng
        self._spool_paths = [p.with_name(f".{p.name}.spool") for p in paths]
        self._spools: list[BinaryIO] = []
        self._index: list[list[tuple[int, int]]] = [[] for _ in paths]
        try:
            for spool in self._spool_paths:
                self._spools.append(open(spool, "wb"))  # noqa: SIM115 - closed in finish/discard
        except BaseException:
            self.discard()
            raise

    def append(self, payload: bytes) -> None:
        shard = int(self._rng.integers(len(self.paths)))
        record = encode_record(payload)
        stream = self._spools[shard]
        self._index[shard].append((stream.tell(), len(record)))
        stream.write(record)

    def finish(self) -> list[Path]:
        """Write every shard in a random record order; removes the spools."""
        for stream in self._spools:
            stream.close()
        try:
            for path, spool, index in zip(self.paths, self._spool_paths, self._index, strict=True):
                order = self._rng.permutation(len(index))
                with open(spool, "rb") as source, atomic_writer(path) as target:
                    for i in order.tolist():
                        offset, length = index[i]
                        source.seek(offset)
                        target.write(source.read(length))
        finally:
            self.discard()
        return self.paths

    def discard(self) -> None:
        for stream in self._spools:
            stream.close()
        for spool in self._spool_paths:
            spool.unlink(missing_ok=True)
