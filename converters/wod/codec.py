"""The WOD-E2E protobuf subset, built from the field tables of the public protos.

Only field numbers and wire types matter on the wire, so the descriptors below declare just the
fields silog reads; the protobuf runtime skips every other field as unknown and accepts repeated
numbers packed or unpacked, whatever the declaration says. Declarations follow the public
proto2 files: ``EgoTrajectoryStates`` arrays are packed, ``intrinsic`` and ``transform`` are not,
so frames written by :func:`encode_frame` look like the released shards.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cache

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message, message_factory

from silog.converters.wod.frame import CameraCalibration, CameraImage, CameraName, WodFrame
from silog.logformat.frames import RouteIntent
from silog.logformat.trajectory import TrajectoryStates

PACKAGE = "waymo.open_dataset"

_F = descriptor_pb2.FieldDescriptorProto
# (number, name, type, label, type_name, packed)
FieldRow = tuple[int, str, int, int, str, bool]
EnumRow = tuple[str, int]  # (value name, number)
OPT, REP = _F.LABEL_OPTIONAL, _F.LABEL_REPEATED

FIELD_TABLES: dict[str, list[FieldRow]] = {
    "Transform": [(1, "transform", _F.TYPE_DOUBLE, REP, "", False)],
    "CameraCalibration": [
        (1, "name", _F.TYPE_INT32, OPT, "", False),
        (2, "intrinsic", _F.TYPE_DOUBLE, REP, "", False),
        (3, "extrinsic", _F.TYPE_MESSAGE, OPT, "Transform", False),
        (4, "width", _F.TYPE_INT32, OPT, "", False),
        (5, "height", _F.TYPE_INT32, OPT, "", False),
        (6, "rolling_shutter_direction", _F.TYPE_INT32, OPT, "", False),
    ],
    "Context": [
        (1, "name", _F.TYPE_STRING, OPT, "", False),
        (2, "camera_calibrations", _F.TYPE_MESSAGE, REP, "CameraCalibration", False),
    ],
    "CameraImage": [
        (1, "name", _F.TYPE_INT32, OPT, "", False),
        (2, "image", _F.TYPE_BYTES, OPT, "", False),
        (3, "pose", _F.TYPE_MESSAGE, OPT, "Transform", False),
    ],
    "Frame": [
        (1, "context", _F.TYPE_MESSAGE, OPT, "Context", False),
        (2, "timestamp_micros", _F.TYPE_INT64, OPT, "", False),
        (4, "images", _F.TYPE_MESSAGE, REP, "CameraImage", False),
    ],
    "EgoTrajectoryStates": [
        (1, "pos_x", _F.TYPE_FLOAT, REP, "", True),
        (2, "pos_y", _F.TYPE_FLOAT, REP, "", True),
        (3, "pos_z", _F.TYPE_FLOAT, REP, "", True),
        (4, "vel_x", _F.TYPE_FLOAT, REP, "", True),
        (5, "vel_y", _F.TYPE_FLOAT, REP, "", True),
        (6, "accel_x", _F.TYPE_FLOAT, REP, "", True),
        (7, "accel_y", _F.TYPE_FLOAT, REP, "", True),
        (8, "preference_score", _F.TYPE_FLOAT, OPT, "", False),
    ],
    # Enums (CameraName.Name, EgoIntent.Intent) are read as int32: the wire is the same varint
    # and an out-of-range value then stays visible instead of being dropped to unknown fields.
    "E2EDFrame": [
        (1, "frame", _F.TYPE_MESSAGE, OPT, "Frame", False),
        (5, "future_states", _F.TYPE_MESSAGE, OPT, "EgoTrajectoryStates", False),
        (6, "past_states", _F.TYPE_MESSAGE, OPT, "EgoTrajectoryStates", False),
        (7, "intent", _F.TYPE_INT32, OPT, "", False),
        (8, "preference_trajectories", _F.TYPE_MESSAGE, REP, "EgoTrajectoryStates", False),
    ],
}


class FrameDecodeError(ValueError):
    """The bytes are not an ``E2EDFrame`` silog can use."""


def build_message_classes(
    tables: dict[str, list[FieldRow]] = FIELD_TABLES,
    *,
    file_name: str = "silog_wod_subset.proto",
    enums: Mapping[str, Mapping[str, Sequence[EnumRow]]] | None = None,
) -> dict[str, type[message.Message]]:
    """Message classes for ``tables``, in a private descriptor pool.

    ``enums`` declares enums nested in a message (message name -> enum name -> values); a field
    of type ``TYPE_ENUM`` names one as ``"<message>.<enum>"``.
    """
    file_proto = descriptor_pb2.FileDescriptorProto(
        name=file_name, package=PACKAGE, syntax="proto2"
    )
    for message_name, rows in tables.items():
        message_proto = file_proto.message_type.add(name=message_name)
        for enum_name, values in (enums or {}).get(message_name, {}).items():
            enum_proto = message_proto.enum_type.add(name=enum_name)
            for value_name, number in values:
                enum_proto.value.add(name=value_name, number=number)
        for number, name, field_type, label, type_name, packed in rows:
            field_proto = message_proto.field.add(
                name=name, number=number, type=field_type, label=label
            )
            if type_name:
                field_proto.type_name = f".{PACKAGE}.{type_name}"
            if packed:
                field_proto.options.packed = True
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_proto)
    return {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))
        for name in tables
    }


@cache
def _classes() -> dict[str, type[message.Message]]:
    return build_message_classes()


def E2EDFrameMessage() -> message.Message:
    return _classes()["E2EDFrame"]()


def _states_from_proto(proto: message.Message) -> TrajectoryStates:
    return TrajectoryStates(
        **{
            name: np.array(getattr(proto, name), dtype=np.float32)
            for name in TrajectoryStates.ARRAY_FIELDS
        },
        preference_score=proto.preference_score if proto.HasField("preference_score") else None,
    )


def _states_to_proto(states: TrajectoryStates, proto: message.Message) -> None:
    for name in TrajectoryStates.ARRAY_FIELDS:
        values = getattr(states, name)
        if len(values):
            getattr(proto, name).extend(values.tolist())
    if states.preference_score is not None:
        proto.preference_score = states.preference_score


def decode_frame(payload: bytes) -> WodFrame:
    """Parse one serialized ``E2EDFrame``. Raises :class:`FrameDecodeError`."""
    proto = E2EDFrameMessage()
    try:
        proto.ParseFromString(payload)
    except message.DecodeError as exc:
        raise FrameDecodeError(f"not a protobuf message: {exc}") from exc
    frame = proto.frame
    name = frame.context.name
    if not proto.HasField("frame") or not name:
        raise FrameDecodeError("no frame.context.name: not an E2EDFrame")
    try:
        images = [CameraImage(CameraName(image.name), image.image) for image in frame.images]
        calibrations = [
            CameraCalibration(
                name=CameraName(c.name),
                intrinsic=_fixed_length(c.intrinsic, 9, "intrinsic"),
                extrinsic=_fixed_length(c.extrinsic.transform, 16, "extrinsic"),
                width=c.width,
                height=c.height,
                rolling_shutter_direction=c.rolling_shutter_direction,
            )
            for c in frame.context.camera_calibrations
        ]
        intent = RouteIntent(proto.intent)
    except ValueError as exc:
        raise FrameDecodeError(f"frame {name}: {exc}") from exc
    return WodFrame(
        name=name,
        images=images,
        calibrations=calibrations,
        past=_states_from_proto(proto.past_states),
        future=_states_from_proto(proto.future_states),
        intent=intent,
        preference_trajectories=[_states_from_proto(t) for t in proto.preference_trajectories],
        timestamp_micros=frame.timestamp_micros,
    )


def _fixed_length(values: Sequence[float], length: int, what: str) -> list[float]:
    if len(values) != length:
        raise ValueError(f"calibration {what} has {len(values)} values, expected {length}")
    return list(values)


def encode_frame(frame: WodFrame) -> bytes:
    """Serialize ``frame`` as an ``E2EDFrame`` in the released files' layout."""
    proto = E2EDFrameMessage()
    context = proto.frame.context
    context.name = frame.name
    for calibration in frame.calibrations:
        c = context.camera_calibrations.add()
        c.name = int(calibration.name)
        c.intrinsic.extend(calibration.intrinsic.tolist())
        c.extrinsic.transform.extend(calibration.extrinsic.reshape(16).tolist())
        c.width = calibration.width
        c.height = calibration.height
        c.rolling_shutter_direction = calibration.rolling_shutter_direction
    proto.frame.timestamp_micros = frame.timestamp_micros
    for image in frame.images:
        i = proto.frame.images.add()
        i.name = int(image.name)
        i.image = image.jpeg
        i.pose.transform.extend(np.eye(4).reshape(16).tolist())
    _states_to_proto(frame.future, proto.future_states)
    _states_to_proto(frame.past, proto.past_states)
    proto.intent = int(frame.intent)
    for trajectory in frame.preference_trajectories:
        _states_to_proto(trajectory, proto.preference_trajectories.add())
    return proto.SerializeToString()


def peek_frame_name(payload_prefix: bytes) -> str | None:
    """``frame.context.name`` from the first bytes of a serialized ``E2EDFrame``.

    Serializers write fields in number order, so the name (field 1 of field 1 of field 1) sits
    within the first few dozen bytes and the catalog pass need not read the images. Returns None
    when the prefix is not enough (or the record is not an E2EDFrame); callers then fall back to
    a full decode.
    """
    path = (1, 1, 1)  # E2EDFrame.frame -> Frame.context -> Context.name
    buf, pos, end = payload_prefix, 0, len(payload_prefix)
    for depth, wanted in enumerate(path):
        while True:
            if pos >= end:
                return None
            key, pos = _read_varint(buf, pos)
            if key is None:
                return None
            number, wire_type = key >> 3, key & 7
            if wire_type == 2:
                length, pos = _read_varint(buf, pos)
                if length is None:
                    return None
                if number == wanted:
                    if depth == len(path) - 1:
                        if pos + length > end:
                            return None
                        try:
                            return buf[pos : pos + length].decode("utf-8")
                        except UnicodeDecodeError:
                            return None
                    end = min(end, pos + length)
                    break
                pos += length
            elif wire_type == 0:
                value, pos = _read_varint(buf, pos)
                if value is None:
                    return None
            elif wire_type in (1, 5):
                pos += 8 if wire_type == 1 else 4
            else:
                return None
    return None


def _read_varint(buf: bytes, pos: int) -> tuple[int | None, int]:
    result = shift = 0
    while pos < len(buf) and shift < 64:
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
    return None, pos
