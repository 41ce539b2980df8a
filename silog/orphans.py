"""Worker processes that end when their parent does.

A pool's workers are spawned, so a ``kill -9`` of the parent would leave them (and, through
their inherited descriptor, multiprocessing's resource tracker) running for good, still
writing. Each worker asks the kernel for SIGKILL when its parent dies (Linux
``PR_SET_PDEATHSIG``) and, where that is not available or the parent was the wrong thread,
a daemon thread notices the reparenting within a fraction of a second and exits.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1
_POLL_S = 0.2


def exit_with_parent(parent_pid: int) -> None:
    """Call first thing in a worker process whose parent has pid ``parent_pid``."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watcher below still ends the process
    if os.getppid() != parent_pid:  # the parent died before the request was in place
        os._exit(1)
    threading.Thread(target=_watch, args=(parent_pid,), daemon=True, name="parent-watch").start()


def _watch(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            # No cleanup: the parent's successor removes partial files under the folder lock.
            os._exit(1)
        time.sleep(_POLL_S)
