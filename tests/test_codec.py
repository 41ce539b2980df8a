import numpy as np
import pytest

from silog.converters.wod.codec import (
    FIELD_TABLES,
    FrameDecodeError,
    build_message_classes,
    decode_frame,
    encode_frame,
    peek_frame_name,
)
from silog.converters.wod.frame import CameraName
from silog.logformat.frames import split_frame_name
from silog.logformat.trajectory import TrajectoryStates
from tests.wod_builders import straight_frame

SEQ = "8e737334b520fdd0c04e36f463b2d211"


def test_encode_decode_round_trip_is_exact() -> None:
    frame = straight_frame(SEQ, 85)
    frame.preference_trajectories = [
        TrajectoryStates(pos_x=[1.5, 2.25], pos_y=[0.1, -0.2], preference_score=7.5),
        TrajectoryStates(preference_score=-1.0),
    ]
    decoded = decode_frame(encode_frame(frame))
    assert decoded == frame
    assert decoded.name == f"{SEQ}-085"
    assert decoded.rated_trajectories == frame.preference_trajectories[:1]


def test_images_matched_to_calibrations_by_name() -> None:
    frame = decode_frame(encode_frame(straight_frame(SEQ, 1)))
    assert [c.name for c in frame.calibrations] != [i.name for i in frame.images]
    for image in frame.images:
        assert frame.calibration_for(image.name).name == image.name
    assert frame.calibration_for(CameraName.UNKNOWN) is None


def _with_packing(packed: bool) -> dict:
    tables = {name: list(rows) for name, rows in FIELD_TABLES.items()}
    for name in ("EgoTrajectoryStates", "CameraCalibration", "Transform"):
        tables[name] = [
            (n, f, t, lab, tn, packed if lab == 3 else p) for n, f, t, lab, tn, p in tables[name]
        ]
    return build_message_classes(tables, file_name=f"packed_{packed}.proto")


@pytest.mark.parametrize("packed", [True, False])
def test_repeated_numbers_accepted_packed_or_unpacked(packed: bool) -> None:
    classes = _with_packing(packed)
    proto = classes["E2EDFrame"]()
    proto.frame.context.name = f"{SEQ}-007"
    proto.past_states.pos_x.extend([-1.0, -0.5, 0.0])
    calibration = proto.frame.context.camera_calibrations.add(name=1, width=4, height=2)
    calibration.intrinsic.extend([float(i) for i in range(9)])
    calibration.extrinsic.transform.extend([float(i) for i in range(16)])
    frame = decode_frame(proto.SerializeToString())
    assert frame.past.pos_x.tolist() == [-1.0, -0.5, 0.0]
    assert frame.calibrations[0].intrinsic.tolist() == list(range(9))
    assert frame.calibrations[0].extrinsic.reshape(16).tolist() == list(range(16))


def test_unknown_fields_are_skipped() -> None:
    tables = {name: list(rows) for name, rows in FIELD_TABLES.items()}
    # Internal E2EDFrame fields 2-4, perception-only Frame fields, an extension number.
    tables["E2EDFrame"] += [(2, "hidden_a", 9, 1, "", False), (3, "hidden_b", 3, 3, "", False)]
    tables["Frame"] += [(5, "lasers", 12, 3, "", False), (1000, "ext", 1, 1, "", False)]
    classes = build_message_classes(tables, file_name="with_unknown.proto")
    proto = classes["E2EDFrame"]()
    proto.ParseFromString(encode_frame(straight_frame(SEQ, 3)))
    proto.hidden_a = "internal"
    proto.hidden_b.extend([1, 2, 3])
    proto.frame.lasers.append(b"\x00" * 100)
    proto.frame.ext = 3.5
    assert decode_frame(proto.SerializeToString()) == straight_frame(SEQ, 3)


def test_peek_frame_name_reads_only_a_prefix() -> None:
    payload = encode_frame(straight_frame(SEQ, 42))
    assert peek_frame_name(payload[:100]) == f"{SEQ}-042"
    assert peek_frame_name(payload[:30]) is None
    assert peek_frame_name(b"") is None


@pytest.mark.parametrize("payload", [b"\xff\xff\xff", b"not a protobuf at all", b""])
def test_not_a_frame(payload: bytes) -> None:
    with pytest.raises(FrameDecodeError):
        decode_frame(payload)


def test_frame_names_split_at_the_last_dash() -> None:
    assert split_frame_name("a-b-c-012") == ("a-b-c", 12)
    assert split_frame_name(f"{SEQ}-1234") == (SEQ, 1234)
    for bad in ("nodash", "-5", "abc-", "abc-x1"):
        with pytest.raises(ValueError):
            split_frame_name(bad)


def test_float32_values_survive_exactly() -> None:
    frame = straight_frame(SEQ, 0)
    frame.future.pos_x = np.array([np.float32(1 / 3), np.float32(1e-30), -0.0], dtype=np.float32)
    assert np.array_equal(decode_frame(encode_frame(frame)).future.pos_x, frame.future.pos_x)
