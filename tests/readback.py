"""Reading converted logs back the way a third-party tool would: the plain mcap reader and the
schema text stored in the file, never silog's own type store."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from silog.schema_decoder import SchemaDecoder


def read_log(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(log_time_ns, decoded message)] for every message of ``path``."""
    decoder = SchemaDecoder()
    by_topic: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema is not None and schema.encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            decoded = decoder.decode(schema.name, schema.data.decode(), message.data)
            by_topic[channel.topic].append((message.log_time, decoded))
    return dict(by_topic)


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as stream:
        return {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
