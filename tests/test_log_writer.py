"""LogWriter.copy_message: a message of another log keeps what that log says of it."""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

from silog.logformat.log_writer import LogWriter


def test_copies_keep_their_encodings_and_a_missing_schema(tmp_path: Path) -> None:
    source, copy = tmp_path / "source.mcap", tmp_path / "copy.mcap"
    with open(source, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("demo.Pose", "jsonschema", b'{"type": "object"}')
        described = writer.register_channel("/pose", "json", schema)
        bare = writer.register_channel("/raw", "cbor", 0)  # MCAP's "no schema"
        writer.add_message(described, log_time=1, data=b"{}", publish_time=1, sequence=7)
        writer.add_message(bare, log_time=2, data=b"\xa0", publish_time=2, sequence=3)
        writer.finish()
    with open(source, "rb") as stream, LogWriter(copy) as log:
        for schema, channel, message in make_reader(stream).iter_messages():
            log.copy_message(schema, channel, message)
    with open(copy, "rb") as stream:
        copied = [
            (
                channel.topic,
                channel.message_encoding,
                (schema.name, schema.encoding, schema.data) if schema else None,
                message.data,
                message.sequence,
            )
            for schema, channel, message in make_reader(stream).iter_messages()
        ]
    assert copied == [
        ("/pose", "json", ("demo.Pose", "jsonschema", b'{"type": "object"}'), b"{}", 7),
        ("/raw", "cbor", None, b"\xa0", 3),
    ]
