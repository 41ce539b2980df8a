"""Recorders announce their join with a liveliness token, so that a replay ending before they
have asked its @schemas, @latched and @metadata keeps answering until they are done: a
subscriber acknowledges nothing, and a short replay is otherwise over before a recorder that
matched its publishers has sent its first query."""

from __future__ import annotations

import time

import zenoh

JOINING_KEY = "silog/@joining"
# Longest a replay waits for a joining recorder: its three queries take milliseconds, but one
# that hangs must not keep the replay from ending.
JOIN_WAIT_S = 5.0


def joining_token(session: zenoh.Session) -> zenoh.LivelinessToken:
    """Declared before the recorder subscribes, so it is known wherever the subscription is
    (both are declarations on the same links, in order); undeclared once it has joined."""
    return session.liveliness().declare_token(f"{JOINING_KEY}/{session.zid()}")


def wait_joiners(session: zenoh.Session, timeout_s: float = JOIN_WAIT_S) -> bool:
    """Block while any recorder is still joining: False at the timeout."""
    deadline = time.monotonic() + timeout_s
    while any(
        reply.ok is not None
        for reply in session.liveliness().get(f"{JOINING_KEY}/*", timeout=timeout_s)
    ):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True
