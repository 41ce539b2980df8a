"""The walk over a chunk's records: the C module and the Python reference do the same thing on
real chunks, on hand-made ones and on damaged ones, error messages included."""

import mmap
import random
import struct
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType

import silog.replay.source as source
from silog.replay.chunk_records import (
    NATIVE,
    parse_message_records,
    parse_message_records_in_python,
)
from silog.replay.source import LogMessage, merged_messages
from tests.replay_helpers import make_log, rewrite_in_chunks, uncompressed_records

WALKS = [
    pytest.param(parse_message_records, id="native"),
    pytest.param(parse_message_records_in_python, id="python"),
]
EVERYTHING = (-1, 1 << 63)
CHANNELS = {1: ("schema-1", "channel-1"), 2: ("schema-2", "channel-2")}


def message_record(channel_id: int, sequence: int, log_time: int, data: bytes) -> bytes:
    head = struct.pack("<HIQQ", channel_id, sequence, log_time, log_time + 1)
    return struct.pack("<BQ", 0x05, len(head) + len(data)) + head + data


def other_record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def walk(parse, records: bytes, *, order: int = 0, lo_hi=EVERYTHING, channels=CHANNELS):
    """(in order, the tuples appended), or the ValueError's message."""
    pending: list[LogMessage] = []
    try:
        in_order = parse(records, 0, len(records), 3, order, *lo_hi, channels, pending, LogMessage)
    except ValueError as exc:
        return ("error", str(exc), [tuple(m) for m in pending])
    return (in_order, [tuple(m) for m in pending])


def both(records: bytes, **options):
    native = walk(parse_message_records, records, **options)
    python = walk(parse_message_records_in_python, records, **options)
    assert native == python
    return python


def test_the_native_walk_is_built() -> None:
    # Without it the replay works, a tenth slower at max rate; a checkout built with gcc and
    # the Python headers (scripts/setup.sh) must have it.
    assert NATIVE, "silog.replay._chunk_records was not built: pip install -e . needs a compiler"


@pytest.mark.parametrize("parse", WALKS)
def test_messages_come_out_as_log_messages_with_every_field(parse) -> None:
    records = (
        message_record(1, 7, 100, b"abc")
        + other_record(0x03, b"\x00" * 5)  # not a message: counted, skipped
        + message_record(2, 8, 200, b"")
    )
    in_order, found = walk(parse, records, order=10 << 32)
    assert in_order is True
    assert found == [
        (100, 3, (10 << 32) + 1, "schema-1", "channel-1", b"abc", 101, 7),
        (200, 3, (10 << 32) + 3, "schema-2", "channel-2", b"", 201, 8),
    ]
    pending: list[LogMessage] = []
    parse(records, 0, len(records), 3, 0, *EVERYTHING, CHANNELS, pending, LogMessage)
    assert type(pending[0]) is LogMessage and pending[0].data == b"abc"


def test_channels_and_times_outside_the_selection_are_left_out() -> None:
    records = b"".join(
        message_record(channel, n, time, bytes([n]))
        for n, (channel, time) in enumerate([(1, 5), (9, 6), (2, 7), (1, 8), (9, 9), (2, 10)])
    )
    assert [m[0] for m in both(records)[1]] == [5, 7, 8, 10]
    assert [m[0] for m in both(records, lo_hi=(7, 8))[1]] == [7, 8]
    assert [m[0] for m in both(records, channels={2: CHANNELS[2]})[1]] == [7, 10]
    assert both(records, channels={})[1] == []


def test_messages_out_of_log_time_order_say_so() -> None:
    records = message_record(1, 0, 50, b"x") + message_record(1, 1, 40, b"y")
    in_order, found = both(records)
    assert in_order is False and [m[0] for m in found] == [50, 40]
    # A message left out does not count.
    assert both(records, lo_hi=(45, 60))[0] is True


def test_places_past_64_bits_stay_exact() -> None:
    # A chunk 16 GB into a log: offset << 32 no longer fits in 64 bits.
    order = (16 << 30) << 32
    found = both(message_record(1, 0, 1, b"") + message_record(2, 0, 2, b""), order=order)[1]
    assert [m[2] for m in found] == [order + 1, order + 2]


@pytest.mark.parametrize(
    ("records", "error"),
    [
        (message_record(1, 0, 1, b"ok") + b"\x05\x01", "ends inside a record header"),
        (
            message_record(1, 0, 1, b"ok") + struct.pack("<BQ", 0x05, 40) + b"\x00" * 30,
            "has a record running 10 bytes past its end",
        ),
        (
            struct.pack("<BQ", 0x05, (1 << 64) - 1) + b"\x00" * 30,
            f"has a record running {(1 << 64) - 1 - 30} bytes past its end",
        ),
        (
            other_record(0x05, b"\x01\x00" + b"\x00" * 10),
            "has a message record of 12 bytes, shorter than a message's fields",
        ),
    ],
    ids=["torn header", "overrun", "huge length", "short message"],
)
def test_damaged_chunks_are_the_same_error_from_both(records: bytes, error: str) -> None:
    outcome = both(records)
    assert outcome[:2] == ("error", error)


def test_random_damage_gets_the_same_outcome_from_both(log: Path) -> None:
    """Bytes of real chunks overwritten at random: both walks agree on every outcome."""
    chunks = uncompressed_chunk_records(log)
    generator = random.Random(5)
    errors = 0
    for trial in range(300):
        records = bytearray(generator.choice(chunks))
        for _ in range(generator.randint(1, 4)):
            at = generator.randrange(len(records))
            records[at] = generator.randrange(256)
        if trial % 3 == 0:
            del records[generator.randrange(len(records)) :]
        errors += both(bytes(records), channels=log_channels(log))[0] == "error"
    assert 0 < errors < 300  # some damage breaks the walk, some only changes values


def test_a_memory_map_walks_like_bytes(tmp_path: Path) -> None:
    records = message_record(1, 0, 1, b"abc") + message_record(2, 1, 2, b"de")
    path = tmp_path / "records"
    path.write_bytes(b"pad" + records)
    with open(path, "rb") as file, mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
        for parse in (parse_message_records, parse_message_records_in_python):
            pending: list[LogMessage] = []
            parse(mapped, 3, 3 + len(records), 0, 0, *EVERYTHING, CHANNELS, pending, LogMessage)
            assert [m.data for m in pending] == [b"abc", b"de"]
        # The walk let go of the map's buffer: it closes.


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("records"), 6)


def log_channels(log: Path) -> dict[int, tuple]:
    with open(log, "rb") as stream:
        summary = make_reader(stream).get_summary()
    return {i: (summary.schemas.get(c.schema_id), c) for i, c in summary.channels.items()}


def uncompressed_chunk_records(log: Path) -> list[bytes]:
    """The records of each chunk of ``log``, which the converter writes uncompressed."""
    with open(log, "rb") as stream:
        summary = make_reader(stream).get_summary()
    data = log.read_bytes()
    spans = (uncompressed_records(data, index) for index in summary.chunk_indexes)
    return [data[start:end] for start, end in spans]


def test_real_chunks_walk_the_same(log: Path) -> None:
    channels = log_channels(log)
    chunks = uncompressed_chunk_records(log)
    walked = [both(records, channels=channels, order=n << 32) for n, records in enumerate(chunks)]
    assert sum(len(found) for _, found in walked) == sum(1 for _ in merged_messages([log]))


@pytest.mark.parametrize("compression", [CompressionType.LZ4, CompressionType.ZSTD])
def test_the_python_walk_reads_logs_like_the_native_one(
    tmp_path: Path, log: Path, compression: CompressionType, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Through the whole reader, on compressed small chunks that overlap in time."""
    small = rewrite_in_chunks(log, tmp_path / "small.mcap", 4096, compression)
    native = [(m.log_time, m.channel.topic, m.data) for m in merged_messages([small])]
    monkeypatch.setattr(source, "parse_message_records", parse_message_records_in_python)
    python = [(m.log_time, m.channel.topic, m.data) for m in merged_messages([small])]
    assert native == python and len(native) == sum(1 for _ in merged_messages([log]))
