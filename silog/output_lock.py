"""One run at a time per output folder.

A run holds an exclusive ``flock`` on ``<folder>/.silog-lock`` while it writes; a second run
that finds it held stops at once with a clear error instead of renaming files under the first.
Worker processes hold a shared lock on ``<folder>/.silog-workers-lock`` for their whole life,
so a run started just after an earlier run's parent was killed waits until that run's workers
(which exit when their parent dies) are gone before it touches the folder. The kernel drops
both locks when their holders exit, however they exit: a stale lock file is harmless.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path

LOCK_FILE = ".silog-lock"
WORKERS_LOCK_FILE = ".silog-workers-lock"
# How long to wait for an earlier run's orphaned workers: they notice their parent's death
# within a fraction of a second, then finish exiting.
WORKER_EXIT_WAIT_S = 10.0


class OutputLockedError(RuntimeError):
    """Another run is writing into the folder."""


@contextlib.contextmanager
def output_lock(
    directory: Path, *, wait_for_workers_s: float = WORKER_EXIT_WAIT_S
) -> Iterator[Path]:
    """Hold the folder's lock for the body; yields the workers' lock file for them to take.
    Both lock files are removed again when the body ends (a killed run leaves them behind,
    harmless and removed by the next run)."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_FILE
    fd = _lock_exclusive(path, directory)
    workers = directory / WORKERS_LOCK_FILE
    waited = False
    try:
        _wait_for_workers(workers, directory, wait_for_workers_s)
        waited = True
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield workers
    finally:
        # The body has ended, so this run's workers have exited (the pool is shut down); an
        # earlier run's orphans may still hold the workers' file when the wait gave up.
        if waited:
            workers.unlink(missing_ok=True)
        path.unlink(missing_ok=True)  # while still held, so no other run holds this inode
        os.close(fd)  # closing the descriptor releases the lock


def _lock_exclusive(path: Path, directory: Path) -> int:
    """An exclusive lock on the file now at ``path``. A run that ends unlinks its lock file
    while holding it, so a lock taken on a file since unlinked is retried on the new one."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_pid(fd)
            os.close(fd)
            raise OutputLockedError(
                f"{directory}: another silog run{f' (pid {holder})' if holder else ''} is "
                "writing into this folder; wait for it to finish or choose another --out"
            ) from None
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


def hold_workers_lock(path: Path) -> int:
    """Called in a worker process: a shared lock held until the process exits."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, fcntl.LOCK_SH)
    return fd


def _wait_for_workers(path: Path, directory: Path, wait_s: float) -> None:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return  # released when fd closes: this run's own workers take it shared
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise OutputLockedError(
                        f"{directory}: worker processes of an earlier run are still writing "
                        "into this folder; try again when they have exited"
                    ) from None
                time.sleep(0.05)
    finally:
        os.close(fd)


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii").strip()
        return int(text) if text else None
    except (OSError, UnicodeDecodeError, ValueError):
        return None
