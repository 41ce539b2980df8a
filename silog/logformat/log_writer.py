"""Writing a silog log: an MCAP file with the ROS 2 profile, CDR messages and ``ros2msg`` schemas.

The file appears under its final name only once it is complete (temp file + rename), so a killed
run never leaves a half-written log that looks finished.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType

from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer

from silog import __version__
from silog.logformat.messages import schema_text, serialize

COMPRESSIONS = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}


def partial_path(final: Path) -> Path:
    return final.with_name(f".{final.name}.partial")


class LogWriter:
    """``with LogWriter(path) as log: log.write(topic, typename, t_ns, msg)``.

    Schemas and channels are registered on first use of a topic. On an exception inside the
    ``with`` block the partial file is removed and nothing appears under ``path``.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, compression: str = "none", chunk_size: int = 4 << 20
    ) -> None:
        self.path = Path(path)
        self._tmp = partial_path(self.path)
        self._stream = open(self._tmp, "wb")  # noqa: SIM115 - closed in close()/abort()
        # The data section's CRC too, so a reader can tell damage outside chunks (metadata,
        # a chunk's head) from a valid log.
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=COMPRESSIONS[compression],
            enable_data_crcs=True,
        )
        self._writer.start(profile="ros2", library=f"silog/{__version__}")
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.message_count = 0

    def channel(
        self,
        topic: str,
        typename: str,
        schema_data: bytes | None = None,
        *,
        schema_encoding: str = "ros2msg",
        message_encoding: str = "cdr",
    ) -> int:
        """The channel of ``topic``, registered on first use with silog's schema of
        ``typename`` or, when copying from another log or a stream, that one's ``schema_data``
        and encodings (an empty name and schema encoding: a channel without a schema)."""
        channel_id = self._channels.get(topic)
        if channel_id is None:
            data = schema_data if schema_data is not None else schema_text(typename).encode()
            key = (typename, schema_encoding, data)
            schema_id = self._schemas.get(key)
            if schema_id is None:
                if not typename and not schema_encoding:
                    schema_id = 0  # MCAP's "no schema"
                else:
                    schema_id = self._writer.register_schema(typename, schema_encoding, data)
                self._schemas[key] = schema_id
            channel_id = self._writer.register_channel(topic, message_encoding, schema_id)
            self._channels[topic] = channel_id
            self._sequence[channel_id] = 0
        return channel_id

    def write(self, topic: str, typename: str, log_time_ns: int, message: object) -> None:
        self.write_raw(topic, typename, log_time_ns, serialize(message, typename))

    def write_raw(
        self,
        topic: str,
        typename: str,
        log_time_ns: int,
        data: bytes,
        *,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        channel_id = self.channel(topic, typename)
        self._writer.add_message(
            channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=self._sequence[channel_id] if sequence is None else sequence,
        )
        self._sequence[channel_id] += 1
        self.message_count += 1

    def copy_message(self, schema: Schema | None, channel: Channel, message: Message) -> None:
        """A message of another log, with its schema, encodings, bytes, times and sequence
        unchanged."""
        name = schema.name if schema else ""
        self.channel(
            channel.topic,
            name,
            schema.data if schema else b"",
            schema_encoding=schema.encoding if schema else "",
            message_encoding=channel.message_encoding,
        )
        self.write_raw(
            channel.topic,
            name,
            message.log_time,
            message.data,
            publish_time_ns=message.publish_time,
            sequence=message.sequence,
        )

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def close(self) -> None:
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        self._stream.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
