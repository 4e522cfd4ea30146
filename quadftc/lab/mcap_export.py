"""A flight as an MCAP file for Foxglove: ``quadftc simulate --mcap``, ``quadftc export --mcap``, ``quadftc fly
--mcap``.

Foxglove's well-known schemas, as protobuf (the ``foxglove-schemas-protobuf`` package; each schema stored as the
FileDescriptorSet of its message and what it imports, as Foxglove reads it), in Foxglove's frames (ROS's: world ENU,
body FLU, which are the paper's):

- ``/tf``: ``foxglove.FrameTransform`` ``world`` -> ``base_link``, the vehicle's true pose, every row;
- ``/pose``: ``foxglove.PoseInFrame``, the same pose in ``world``;
- ``/scene``: ``foxglove.SceneUpdate`` at 10 Hz: the vehicle (its body and four arms, in ``base_link``), one thrust
  arrow per motor (length: applied w^2 / w2max), the trail flown so far and the reference point, in ``world``;

and every column of flight.csv as plottable JSON channels (a JSON schema each): ``/state`` (the 12 states, paper
order and units), ``/reference``, ``/control`` (u commanded and after the saturation filter, attitude set-point),
``/motors`` (w^2 commanded, applied, caps). Log times are boot time as in the ULog (mission time + ``t0_us``), ns.

Only these commands import the ``mcap`` and ``foxglove-schemas-protobuf`` packages (the ``logs`` extra).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from mavframe.flight_mcap import file_descriptor_set
from quadftc.lab.flight_data import (
    ATT_REF_COLUMNS,
    CAP_COLUMNS,
    REF_COLUMNS,
    STATE_COLUMNS,
    UCMD_COLUMNS,
    USAT_COLUMNS,
    W2_COLUMNS,
    W2CMD_COLUMNS,
    FlightData,
)
from quadftc.lab.ulog_export import FlightMeta
from quadrotor.frames import quaternion_from_euler

SCENE_INTERVAL_US = 100_000
TRAIL_POINTS = 400  # the trail keeps this many points (decimated to the scene's rate)
ARM_M = 0.25  # the paper's arm length (docs/readings.md): only the picture's scale
# motor i's arm direction in base_link (FLU), the paper's "+" layout: 1 front, 2 left, 3 back, 4 right
ARM_DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))
CHANNELS = {"/state": STATE_COLUMNS, "/reference": REF_COLUMNS,
            "/control": (*UCMD_COLUMNS, *USAT_COLUMNS, *ATT_REF_COLUMNS),
            "/motors": (*W2CMD_COLUMNS, *W2_COLUMNS, *CAP_COLUMNS)}


def _json_schema(fields: tuple[str, ...]) -> bytes:
    return json.dumps({"type": "object", "properties": {"t": {"type": "number"}, **{
        f: {"type": ["number", "null"]} for f in fields}}, "required": ["t", *fields]}).encode()


def _quat(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of body FLU in world ENU from the paper's ZYX Euler angles."""
    return quaternion_from_euler(float(phi), float(theta), float(psi))  # type: ignore[no-any-return]


def write_flight_mcap(path: Path, data: FlightData, meta: FlightMeta) -> Path:
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform  # optional: the logs extra
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive  # optional: the logs extra
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame  # optional: the logs extra
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # optional: the logs extra
    from mcap.writer import CompressionType, Writer  # optional: the logs extra

    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="quadftc")
        ids: dict[str, int] = {}
        for topic, cls in (("/tf", FrameTransform), ("/pose", PoseInFrame), ("/scene", SceneUpdate)):
            sid = w.register_schema(cls.DESCRIPTOR.full_name, "protobuf", file_descriptor_set(cls.DESCRIPTOR))
            ids[topic] = w.register_channel(topic, "protobuf", sid)
        for topic, fields in CHANNELS.items():
            sid = w.register_schema(f"quadftc{topic.replace('/', '.')}", "jsonschema", _json_schema(fields))
            ids[topic] = w.register_channel(topic, "json", sid)
        w.add_metadata("flight", {"home": json.dumps(vars(meta.home)), "fault": json.dumps(meta.fault),
                                  "frames": "world ENU (origin: home), base_link FLU; the paper's"})
        groups = {"/state": data.x, "/reference": data.ref,
                  "/control": np.column_stack([data.u_cmd, data.u_sat, data.att_ref]),
                  "/motors": np.column_stack([data.w2_cmd, data.w2, data.w2_cap])}
        trail: list[tuple[float, float, float]] = []
        next_scene = 0
        for k in range(len(data.t)):
            t_us = meta.t0_us + int(round(data.t[k] * 1e6))
            ns = t_us * 1000
            x = data.x[k]
            q = _quat(x[0], x[2], x[4])
            tf = FrameTransform(parent_frame_id="world", child_frame_id="base_link")
            tf.timestamp.FromNanoseconds(ns)
            tf.translation.x, tf.translation.y, tf.translation.z = float(x[6]), float(x[8]), float(x[10])
            tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = q
            w.add_message(ids["/tf"], ns, tf.SerializeToString(), ns, k)
            pose = PoseInFrame(frame_id="world")
            pose.timestamp.FromNanoseconds(ns)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = tf.translation.x, tf.translation.y, \
                tf.translation.z
            pose.pose.orientation.CopyFrom(tf.rotation)
            w.add_message(ids["/pose"], ns, pose.SerializeToString(), ns, k)
            for topic, fields in CHANNELS.items():
                row = groups[topic][k]
                msg = {"t": float(data.t[k]), **{f: (float(v) if math.isfinite(v) else None)
                                                 for f, v in zip(fields, row.tolist(), strict=True)}}
                w.add_message(ids[topic], ns, json.dumps(msg).encode(), ns, k)
            if t_us >= next_scene:
                next_scene = t_us + SCENE_INTERVAL_US
                trail.append((float(x[6]), float(x[8]), float(x[10])))
                del trail[:-TRAIL_POINTS]
                up = SceneUpdate()
                vehicle = up.entities.add(id="vehicle", frame_id="base_link", frame_locked=True)
                vehicle.timestamp.FromNanoseconds(ns)
                body = vehicle.cubes.add(size={"x": 0.12, "y": 0.12, "z": 0.05})
                body.color.r, body.color.g, body.color.b, body.color.a = 0.2, 0.2, 0.25, 1.0
                for i, (ax, ay) in enumerate(ARM_DIRECTIONS):
                    arm = vehicle.cubes.add()
                    arm.pose.position.x, arm.pose.position.y = ax * ARM_M / 2, ay * ARM_M / 2
                    arm.size.x, arm.size.y, arm.size.z = (ARM_M if ax else 0.02), (ARM_M if ay else 0.02), 0.02
                    arm.color.r, arm.color.g, arm.color.b, arm.color.a = 0.5, 0.5, 0.5, 1.0
                    thrust = float(data.w2[k, i]) / meta.w2_max if math.isfinite(data.w2[k, i]) else 0.0
                    arrow = vehicle.arrows.add(shaft_length=max(1e-3, 0.3 * thrust), shaft_diameter=0.015,
                                               head_length=0.04, head_diameter=0.03)
                    arrow.pose.position.x, arrow.pose.position.y = ax * ARM_M, ay * ARM_M
                    # an arrow points along its pose's x axis: turned to the body's z (up)
                    arrow.pose.orientation.w, arrow.pose.orientation.y = math.sqrt(0.5), -math.sqrt(0.5)
                    arrow.color.r, arrow.color.g, arrow.color.b, arrow.color.a = 1.0, 0.4, 0.1, 1.0
                world = up.entities.add(id="trail", frame_id="world")
                world.timestamp.FromNanoseconds(ns)
                line = world.lines.add(type=LinePrimitive.LINE_STRIP, thickness=0.02)
                line.pose.orientation.w = 1.0
                line.color.r, line.color.g, line.color.b, line.color.a = 0.1, 0.5, 1.0, 1.0
                for px, py, pz in trail:
                    line.points.add(x=px, y=py, z=pz)
                r = data.ref[k]
                if math.isfinite(r[0]):
                    ref = up.entities.add(id="reference", frame_id="world")
                    ref.timestamp.FromNanoseconds(ns)
                    s = ref.spheres.add(size={"x": 0.08, "y": 0.08, "z": 0.08})
                    s.pose.position.x, s.pose.position.y, s.pose.position.z = float(r[0]), float(r[1]), float(r[2])
                    s.pose.orientation.w = 1.0
                    s.color.r, s.color.g, s.color.b, s.color.a = 0.1, 0.9, 0.2, 0.8
                w.add_message(ids["/scene"], ns, up.SerializeToString(), ns, k)
        w.finish()
    return path
