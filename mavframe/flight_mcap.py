"""The vehicle's samples as an MCAP for Foxglove: ``sitl_plant --mcap PATH``, beside its ULog.

Another writer over the ULog's stream of samples, not a second recording: the plant's logger
(sitl_plant/flight_log.py) hands this writer the very :class:`mavframe.flight_ulog.VehicleSample` it has just
written to the ULog, at the same boot time, so the MCAP holds one message per channel at each ULog sample (every
10 ms of mission time at PX4's intervals: its fastest topic, the attitude ground truth) and nothing the ULog was not
given.

In Foxglove's frames (ROS's: world ENU, body FLU, the paper's) and its well-known schemas, as the lab's MCAP
(quadftc/lab/mcap_export.py) has them: ``/tf`` ``foxglove.FrameTransform`` world -> base_link and ``/pose``
``foxglove.PoseInFrame``, the true pose; and JSON channels: ``/state`` (the 12 true states, paper order and
units), ``/motors`` (``w2_1..4`` applied, ``w2_cap_1..4``, paper units), ``/setpoint`` (the set-point the vehicle
flies, ENU, NaN -> null where it has none), each with ``t`` (mission s). Log times: boot time, ns.

Imports ``mcap`` and ``foxglove-schemas-protobuf`` (the ``logs`` extra) only when a file is opened.
"""

from __future__ import annotations

import json
import math
import os
from typing import IO, Any

from mavframe.flight_ulog import VehicleSample
from quadrotor.frames import quaternion_from_euler
from quadrotor.geodetic import Home

STATE_FIELDS = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "x", "dx", "y", "dy", "z", "dz")
MOTOR_FIELDS = (*(f"w2_{i}" for i in range(1, 5)), *(f"w2_cap_{i}" for i in range(1, 5)))
SETPOINT_FIELDS = ("x_sp", "y_sp", "z_sp", "vx_sp", "vy_sp", "vz_sp", "psi_sp")
JSON_CHANNELS = {"/state": STATE_FIELDS, "/motors": MOTOR_FIELDS, "/setpoint": SETPOINT_FIELDS}


def file_descriptor_set(descriptor: Any) -> bytes:
    """A protobuf message's schema as Foxglove reads it: the FileDescriptorSet of its file and what it imports."""
    from google.protobuf import descriptor_pb2  # optional: the logs extra

    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: Any) -> None:
        if fd.name in seen:
            return
        for dep in fd.dependencies:
            add(dep)
        seen.add(fd.name)
        proto = descriptor_pb2.FileDescriptorProto()
        fd.CopyToProto(proto)
        fds.file.append(proto)

    add(descriptor.file)
    return fds.SerializeToString()


def _json_schema(fields: tuple[str, ...]) -> bytes:
    return json.dumps({"type": "object", "properties": {"t": {"type": "number"}, **{
        f: {"type": ["number", "null"]} for f in fields}}, "required": ["t", *fields]}).encode()


def _num(v: float) -> float | None:
    return v if math.isfinite(v) else None


class FlightMcap:
    def __init__(self, path: str | os.PathLike[str], home: Home) -> None:
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform  # optional: the logs extra
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame  # optional: the logs extra
        from mcap.writer import CompressionType, Writer  # optional: the logs extra

        self._tf_cls, self._pose_cls = FrameTransform, PoseInFrame
        self._file: IO[bytes] | None = open(path, "wb")  # noqa: SIM115 (closed in close())
        w = self._w = Writer(self._file, compression=CompressionType.ZSTD)
        w.start(profile="", library="quadftc sitl_plant")
        self._ids: dict[str, int] = {}
        for topic, cls in (("/tf", FrameTransform), ("/pose", PoseInFrame)):
            sid = w.register_schema(cls.DESCRIPTOR.full_name, "protobuf", file_descriptor_set(cls.DESCRIPTOR))
            self._ids[topic] = w.register_channel(topic, "protobuf", sid)
        for topic, fields in JSON_CHANNELS.items():
            sid = w.register_schema(f"quadftc{topic.replace('/', '.')}", "jsonschema", _json_schema(fields))
            self._ids[topic] = w.register_channel(topic, "json", sid)
        w.add_metadata("flight", {"home": json.dumps(vars(home)),
                                  "frames": "world ENU (origin: home), base_link FLU; the paper's"})
        self._seq = 0

    def write(self, t_us: int, s: VehicleSample) -> None:
        """One ULog sample (``t_us`` boot time, as the ULog's)."""
        w, ids, ns, seq = self._w, self._ids, t_us * 1000, self._seq
        self._seq += 1
        x = [float(v) for v in s.x_true]
        q = quaternion_from_euler(x[0], x[2], x[4])
        tf = self._tf_cls(parent_frame_id="world", child_frame_id="base_link")
        tf.timestamp.FromNanoseconds(ns)
        tf.translation.x, tf.translation.y, tf.translation.z = x[6], x[8], x[10]
        tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = (float(v) for v in q)
        w.add_message(ids["/tf"], ns, tf.SerializeToString(), ns, seq)
        pose = self._pose_cls(frame_id="world")
        pose.timestamp.FromNanoseconds(ns)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x[6], x[8], x[10]
        pose.pose.orientation.CopyFrom(tf.rotation)
        w.add_message(ids["/pose"], ns, pose.SerializeToString(), ns, seq)
        t = s.t_mission_us * 1e-6
        sp = s.setpoint.tolist()
        e, n, u, ve, vn, vu, psi = sp
        values = {"/state": x, "/motors": [*s.w2.tolist(), *s.w2_cap.tolist()],
                  "/setpoint": [e, n, u, ve, vn, vu, psi]}
        for topic, fields in JSON_CHANNELS.items():
            msg = {"t": t, **{f: _num(float(v)) for f, v in zip(fields, values[topic], strict=True)}}
            w.add_message(ids[topic], ns, json.dumps(msg).encode(), ns, seq)

    def close(self) -> None:
        if self._file is not None:
            f, self._file = self._file, None
            try:
                self._w.finish()
            finally:
                f.close()

    def abandon(self) -> None:
        """After a failed write: close the file as it is (the disk refused; there is no footer to add)."""
        if self._file is not None:
            f, self._file = self._file, None
            f.close()
