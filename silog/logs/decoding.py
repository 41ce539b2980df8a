"""Messages decoded with the schema their log stores, decode failures as located errors."""

from __future__ import annotations

import os
from typing import Any

from mcap.records import Schema

from silog.logs.errors import LogError
from silog.logs.layout import LogSummary
from silog.schema_decoder import SchemaDecoder


def decode_or_raise(
    decoder: SchemaDecoder,
    log: str | os.PathLike[str] | LogSummary,
    topic: str,
    schema: Schema | None,
    data: bytes,
) -> Any:
    """A message decoded with its schema; a schema or message that does not decode (damage
    the checksums did not cover, or a log from another writer) is a LogError naming both."""
    path = log.path if isinstance(log, LogSummary) else log
    if schema is None:
        raise LogError(f"{path}: {topic} has no schema to decode it with")
    try:
        return decoder.decode(schema.name, schema.data.decode(), data)
    except Exception as exc:  # rosbags' TypesysError, KeyError, struct.error, UnicodeDecodeError
        raise LogError(
            f"{path}: a {topic} message does not decode with schema {schema.name!r}: "
            f"{type(exc).__name__}: {exc}"
        ) from None
