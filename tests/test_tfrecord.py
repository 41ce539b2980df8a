from pathlib import Path

import crc32c
import pytest

from silog.converters.wod.tfrecord import (
    CorruptRecordError,
    TruncatedRecordError,
    encode_record,
    iter_payloads,
    masked_crc32c,
)


def test_crc32c_check_value() -> None:
    assert crc32c.crc32c(b"123456789") == 0xE3069283
    assert crc32c.crc32c(b"hello") == 0x9A71BB4C


def test_masked_crc_vectors_from_the_reference() -> None:
    assert masked_crc32c(bytes(8)) == 0x07980329
    assert masked_crc32c(b"") == 0xA282EAD8
    # Real Waymo fixture: the length bytes of pvps_data_one_frame.tfrecord.
    assert masked_crc32c(bytes.fromhex("b617210000000000")) == 0xB139BD58


def test_record_bytes_match_reference_vectors() -> None:
    assert encode_record(b"").hex() == "000000000000000029039807d8ea82a2"
    assert encode_record(b"hello").hex() == "0500000000000000eab2043e68656c6c6fbb1f1c19"


def test_round_trip_of_several_records(tmp_path: Path) -> None:
    payloads = [b"", b"a", b"x" * 70_000, bytes(range(256))]
    path = tmp_path / "f.tfrecord"
    path.write_bytes(b"".join(encode_record(p) for p in payloads))
    assert list(iter_payloads(path)) == payloads


def test_length_crc_mismatch_names_file_and_offset(tmp_path: Path) -> None:
    first, second = encode_record(b"one"), bytearray(encode_record(b"two"))
    second[8] ^= 0xFF  # the length CRC of the second record
    path = tmp_path / "f.tfrecord"
    path.write_bytes(first + bytes(second))
    with pytest.raises(CorruptRecordError) as info:
        list(iter_payloads(path))
    assert info.value.offset == len(first)
    assert str(path) in str(info.value) and "length CRC" in str(info.value)


def test_data_crc_mismatch(tmp_path: Path) -> None:
    record = bytearray(encode_record(b"payload"))
    record[13] ^= 0x01  # a payload byte
    path = tmp_path / "f.tfrecord"
    path.write_bytes(bytes(record))
    with pytest.raises(CorruptRecordError, match="data CRC"):
        list(iter_payloads(path))


@pytest.mark.parametrize("cut", [1, 5, 12, 15])
def test_truncated_file(tmp_path: Path, cut: int) -> None:
    data = encode_record(b"first") + encode_record(b"second")
    path = tmp_path / "f.tfrecord"
    path.write_bytes(data[:-cut])
    with pytest.raises(TruncatedRecordError) as info:
        list(iter_payloads(path))
    assert info.value.offset == len(encode_record(b"first"))
