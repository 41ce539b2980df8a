"""The ROS 2 message types of a silog log: the standard ones from the Humble type store plus the
``silog_msgs`` definitions shipped as ``.msg`` text in ``silog/msg``.

Every log stores each schema's full ``ros2msg`` text, so readers never need this module.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

CUSTOM_PACKAGE = "silog_msgs"


@cache
def typestore() -> Typestore:
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for entry in sorted(resources.files("silog").joinpath("msg").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".msg"):
            typename = f"{CUSTOM_PACKAGE}/msg/{entry.name.removesuffix('.msg')}"
            types.update(get_types_from_msg(entry.read_text(), typename))
    store.register(types)
    return store


def message_class(typename: str) -> type:
    return typestore().types[typename]


@cache
def schema_text(typename: str) -> str:
    """The ``ros2msg`` schema text (the type followed by its dependencies) that MCAP stores."""
    return typestore().generate_msgdef(typename, ros_version=2)[0]


def serialize(message: object, typename: str) -> bytes:
    return bytes(typestore().serialize_cdr(message, typename))
