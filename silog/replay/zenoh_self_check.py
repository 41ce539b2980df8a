"""The pub/sub self-check of ``silog zenoh doctor``: two sessions on a free loopback port, one
publishing and one subscribed, and whether a sample gets through within five seconds."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from silog.replay.zenoh_config import ZenohSettings, free_loopback_port

KEY = "silog/doctor/self-check"
TIMEOUT_S = 5.0


@dataclass(frozen=True)
class SelfCheck:
    endpoint: str
    ok: bool
    seconds: float  # until the first sample arrived, or the time given up after

    def to_json(self) -> dict[str, Any]:
        return {"endpoint": self.endpoint, "ok": self.ok, "seconds": round(self.seconds, 3)}


def self_check(open_session: Callable[[ZenohSettings], Any], *, shared_memory: bool) -> SelfCheck:
    """Publish on one session until the other, connected to it over loopback, receives; the
    sessions are opened with ``open_session`` and closed before this returns."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    got = threading.Event()
    with contextlib.ExitStack() as resources:
        publisher_session = open_session(
            ZenohSettings(listen=[endpoint], shared_memory=shared_memory)
        )
        resources.callback(publisher_session.close)
        subscriber_session = open_session(
            ZenohSettings(connect=[endpoint], shared_memory=shared_memory)
        )
        resources.callback(subscriber_session.close)
        subscriber = subscriber_session.declare_subscriber(KEY, lambda _sample: got.set())
        resources.callback(subscriber.undeclare)
        started = time.monotonic()
        while not got.is_set() and time.monotonic() - started < TIMEOUT_S:
            publisher_session.put(KEY, b"ping")
            got.wait(0.05)
        latency = time.monotonic() - started
    return SelfCheck(endpoint, got.is_set(), latency)
