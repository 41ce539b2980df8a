"""Small pieces the CLI tests share: a free loopback port, and output with rich's wrapping
undone."""

from __future__ import annotations

import socket


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def unwrapped(output: str) -> str:
    """CLI output with rich's line wrapping undone."""
    return " ".join(output.split())
