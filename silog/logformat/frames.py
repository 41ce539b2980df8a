"""Frame names and the routing command: the vocabulary every dataset adapter shares.

A frame is named ``<sequence id>-<frame index>`` (the index zero-padded to three digits), as
WOD-E2E names its ``E2EDFrame`` records; the routing command is WOD-E2E's
``EgoIntent.Intent``, the value of ``/wod/route``.
"""

from __future__ import annotations

import enum


class RouteIntent(enum.IntEnum):
    """``EgoIntent.Intent``: the high-level routing command."""

    UNKNOWN = 0
    GO_STRAIGHT = 1
    GO_LEFT = 2
    GO_RIGHT = 3


def split_frame_name(name: str) -> tuple[str, int]:
    """``"<id>-<index>"`` -> ``(id, index)``, split at the last dash.

    Raises ValueError when there is no dash or the suffix is not an integer.
    """
    sequence_id, dash, suffix = name.rpartition("-")
    if not dash or not sequence_id or not suffix.isdigit():
        raise ValueError(f"frame name {name!r} is not '<sequence id>-<frame index>'")
    return sequence_id, int(suffix)


def frame_name(sequence_id: str, index: int) -> str:
    return f"{sequence_id}-{index:03d}"
