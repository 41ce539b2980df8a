"""Zenoh keys checked before a session opens, and zenoh's refusals as one-line errors, for
`silog replay`, `silog record`, `silog echo` and `silog zenoh doctor`."""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from pathlib import Path

from silog.cli.common import EXIT_USAGE, fail


def checked_key_prefix(given: str | None, log: Path, topics: list[str]) -> str:
    """The --key-prefix (default silog/<log name>), checked with every topic's key under it
    before a session opens: zenoh would refuse a bad one only at its first declaration."""
    from silog.replay.zenoh_sink import topic_key

    if given is not None:
        prefix = given.strip("/")
        check_key(prefix, f"--key-prefix {given!r}")
    else:
        prefix = f"silog/{log.stem}"
        check_key(prefix, f"the default key prefix {prefix!r} (from {log.name})", "--key-prefix")
    for topic in topics:
        check_key(topic_key(prefix, topic), f"topic {topic!r}", "--exclude to leave it out")
    return prefix


def check_key(key: str, what: str, remedy: str | None = None, *, wildcards: bool = False) -> None:
    """``key`` as a Zenoh key expression (with ``wildcards``) or a plain key; else a usage
    error naming ``what`` and the ``remedy``."""
    import zenoh

    from silog.replay.zenoh_config import describe_zenoh_error

    try:
        zenoh.KeyExpr(key)
        problem = None if wildcards or "*" not in key else "a key to publish on has no wildcards"
    except zenoh.ZError as exc:
        problem = re.sub(r"^Invalid Key Expr `.*?`: ", "", describe_zenoh_error(exc))
    if problem is not None:
        hint = f"; pass {remedy}" if remedy else ""
        fail(f"{what} is not a valid Zenoh key ({problem}){hint}", EXIT_USAGE)


def receiver_prefix(key_expr: str, prefix: str | None) -> str | None:
    """Check KEY_EXPR and the replay's prefix of `silog record`/`silog echo` before a session
    opens; the prefix as given (None: the Receiver derives it)."""
    from silog.replay.record import prefix_of

    check_key(key_expr, f"KEY_EXPR {key_expr!r}", wildcards=True)
    effective = (prefix or prefix_of(key_expr)).strip("/")
    if not effective:
        fail(f"cannot tell the replay's key prefix from {key_expr!r}: pass --prefix", EXIT_USAGE)
    check_key(effective, f"the key prefix {effective!r}", "--prefix")
    return prefix


@contextlib.contextmanager
def zenoh_errors(what: str) -> Iterator[None]:
    """zenoh.ZError (a declaration or query zenoh refuses) as a one-line error."""
    import zenoh

    from silog.replay.zenoh_config import describe_zenoh_error

    try:
        yield
    except zenoh.ZError as exc:
        fail(f"{what}: {describe_zenoh_error(exc)}")
