"""Re-stamped and template-filled messages are byte-identical to full serialization."""

import numpy as np
import pytest

from silog.converters.wod.frame import CameraName
from silog.converters.wod.to_mcap import camera_info
from silog.logformat.frame_writer import ego_marker
from silog.logformat.messages import message_class, serialize
from silog.logformat.ros_builders import header
from silog.logformat.stamped_cdr import TrailingBytesTemplate, restamp
from tests.wod_builders import calibration

TIMES = [0, 1, 999_999_999, 1_000_000_000, 8_500_000_000, 1_734_000_000_123_456_789]


@pytest.mark.parametrize("t", TIMES)
def test_restamped_camera_info_and_marker_equal_full_serialization(t: int) -> None:
    cal = calibration(CameraName.FRONT_LEFT)
    info_type = "sensor_msgs/msg/CameraInfo"
    template = serialize(camera_info(cal, 0, "camera_front_left_optical"), info_type)
    assert restamp(template, t) == serialize(
        camera_info(cal, t, "camera_front_left_optical"), info_type
    )
    marker_type = "visualization_msgs/msg/Marker"
    assert restamp(serialize(ego_marker(0), marker_type), t) == serialize(
        ego_marker(t), marker_type
    )


@pytest.mark.parametrize("t", TIMES)
@pytest.mark.parametrize("size", [0, 1, 3, 4, 5, 1000])
@pytest.mark.parametrize("frame_id", ["camera_front_optical", "camera_rear_optical", "x"])
def test_image_template_equals_full_serialization(t: int, size: int, frame_id: str) -> None:
    image_type = "sensor_msgs/msg/CompressedImage"
    image = message_class(image_type)
    empty = image(header=header(0, frame_id), format="jpeg", data=np.zeros(0, dtype=np.uint8))
    data = bytes(range(256)) * 4
    data = data[:size]
    full = image(
        header=header(t, frame_id), format="jpeg", data=np.frombuffer(data, dtype=np.uint8)
    )
    assert TrailingBytesTemplate(serialize(empty, image_type)).fill(t, data) == serialize(
        full, image_type
    )


def test_templates_refuse_what_they_cannot_patch() -> None:
    with pytest.raises(ValueError, match="little-endian"):
        restamp(b"\x00\x00\x00\x00" + bytes(12), 5)
    with pytest.raises(ValueError, match="empty byte array"):
        TrailingBytesTemplate(b"\x00\x01\x00\x00" + bytes(8) + b"\x01\x00\x00\x00")
