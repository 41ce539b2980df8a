"""Why a bag cannot be converted: every error of ``silog convert rosbag`` is a
:class:`BagImportError`, whose message names the bag, and the topic and time."""

from __future__ import annotations


class BagImportError(Exception):
    """A bag that cannot be converted; the message names the bag, and the topic and time."""


class BagReadError(BagImportError):
    """The bag cannot be opened or read (not a bag, corrupt, unsupported storage)."""


class MissingTopicError(BagImportError):
    """A mapped topic the bag does not have, or has no messages on."""


class MessageTypeError(BagImportError):
    """A mapped topic that carries another message type than its role needs."""


class BadMessageError(BagImportError):
    """A message whose content cannot be used (zero stamp, unknown encoding or route)."""


class BagTooShortError(BagImportError):
    """No frame has the 3.75 s of past and 5 s of future ego motion a clip needs."""


def clock_text(t_ns: int) -> str:
    """A bag time as the error messages name it: ``t=12.345 s``."""
    return f"t={t_ns / 1e9:.3f} s"
