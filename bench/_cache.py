"""Generated benchmark inputs, kept between runs under ``bench_out/``.

A folder counts as built once its ``.complete`` marker exists: an interrupted build is thrown
away and redone, never used half-written.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from pathlib import Path


def cached_folder(folder: Path, build: Callable[[Path], str | None]) -> Path:
    """``folder``, built by ``build(folder)`` unless a complete copy is there already.

    ``build`` may return a note to print after the build time.
    """
    done = folder / ".complete"
    if not done.exists():
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        started = time.perf_counter()
        note = build(folder)
        took = time.perf_counter() - started
        print(
            f"  generated {folder.name} in {took:.1f} s{f' ({note})' if note else ''}", flush=True
        )
        done.touch()
    return folder
