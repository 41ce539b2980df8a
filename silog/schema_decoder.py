"""Decoding CDR messages from nothing but their ``ros2msg`` schema text.

This is how any reader of a silog log, or a late joiner of a replay, gets at the messages: the
schema text stored with the data is enough, no installed message packages needed.
"""

from __future__ import annotations

from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

_SEPARATOR = "=" * 80


def _ros2_name(name: str) -> str:
    """``pkg/Type`` (as MSG: lines spell it) -> ``pkg/msg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else name


def types_from_schema_text(schema_name: str, text: str) -> dict[str, Any]:
    """Every type defined by a concatenated ``ros2msg`` schema (main type first, then ``MSG:``
    sections for its dependencies)."""
    types: dict[str, Any] = {}
    name = _ros2_name(schema_name)
    for number, section in enumerate(text.split(_SEPARATOR)):
        lines = section.strip("\n").splitlines()
        if number > 0:
            if not lines or not lines[0].startswith("MSG: "):
                raise ValueError(f"schema {schema_name}: section {number} has no 'MSG: ' line")
            name = _ros2_name(lines[0][5:].strip())
            lines = lines[1:]
        types.update(get_types_from_msg("\n".join(lines), name))
    return types


class SchemaDecoder:
    """Deserializes CDR bytes given the schema name and text they were written with.

    Each distinct schema text gets a type store of its own, built once: two logs may carry
    different definitions under one type name (a field added between versions), and each must
    decode with its own. Building a store is the expensive part (rosbags generates code), so
    one decoder is meant to be shared across many logs.
    """

    def __init__(self) -> None:
        self._stores: dict[tuple[str, str], tuple[Typestore, str]] = {}

    def decode(self, schema_name: str, text: str, data: bytes) -> Any:
        key = (schema_name, text)
        entry = self._stores.get(key)
        if entry is None:
            store = get_typestore(Stores.EMPTY)
            store.register(types_from_schema_text(schema_name, text))
            entry = self._stores[key] = (store, _ros2_name(schema_name))
        store, typename = entry
        return store.deserialize_cdr(data, typename)
