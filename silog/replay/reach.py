"""Whether a replay's session reaches anyone, said once a few seconds in: a replay that nobody
receives (no router on the default endpoint, say) would otherwise play to its end without a word."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import zenoh

REACH_TIMEOUT_S = 3.0
_POLL_S = 0.1


def reaches_anyone(session: zenoh.Session) -> bool:
    """Whether the session is connected to a router or to another peer (a subscriber reaches
    a peer session through one or the other)."""
    info = session.info
    return bool(info.routers_zid()) or bool(info.peers_zid())


class ReachWatch:
    """Calls ``on_alone`` once, from its own thread, when ``reached`` is still False after
    ``timeout_s``; stops asking once it is True or the watch is closed."""

    def __init__(
        self,
        reached: Callable[[], bool],
        on_alone: Callable[[], None],
        timeout_s: float = REACH_TIMEOUT_S,
    ) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._watch, args=(reached, on_alone, timeout_s), name="silog-reach", daemon=True
        )
        self._thread.start()

    def _watch(
        self, reached: Callable[[], bool], on_alone: Callable[[], None], timeout_s: float
    ) -> None:
        deadline = time.monotonic() + timeout_s
        while not self._stop.wait(_POLL_S):
            if reached():
                return
            if time.monotonic() >= deadline:
                on_alone()
                return

    def close(self) -> None:
        """Stop watching (before the session closes: the watch asks the session)."""
        self._stop.set()
        self._thread.join()
