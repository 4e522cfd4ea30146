"""``sitl_plant --mcap PATH``: the ULog's samples as an MCAP, read with mcap's own reader and decoded with the
schemas the file carries: one message per channel at each ULog sample time, the true pose and states equal to the
ULog's ground truth, the motors to its actuator_motors, the set-point to its vehicle_local_position_setpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from plant_flight import arm_and_start, fly, hover_items, upload
from plant_harness import mavlink
from pyulog import ULog

from quadrotor.airframe import load_airframe

pytestmark = pytest.mark.processes
M = mavlink
_EVENT_TOPICS = ("vehicle_status", "vehicle_land_detected")  # logged on change, not sampled


def _decoder(schema):
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def _read_mcap(path):
    out: dict[str, dict[int, object]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        kinds = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name) for c in summary.channels.values()}
        classes = {}
        for schema, channel, message in reader.iter_messages():
            if schema.encoding == "protobuf":
                cls = classes.setdefault(schema.id, _decoder(schema))
                body = cls.FromString(message.data)
            else:
                body = json.loads(message.data)
                assert set(body) == set(json.loads(schema.data)["required"])
            out.setdefault(channel.topic, {})[message.log_time] = body
    return kinds, out


def test_plant_mcap_holds_the_ulog_samples(start_plant, tmp_path):
    ulg, mc = tmp_path / "f.ulg", tmp_path / "f.mcap"
    p = start_plant("--ulog", str(ulg), "--mcap", str(mc))
    g, c = p.gcs, p.comp
    assert upload(g, hover_items(z=2.0, hold_s=5.0)) == M.MAV_MISSION_ACCEPTED
    assert mc.stat().st_size == 0  # nothing before arming, as the ULog (the command line checked it is writable)
    arm_and_start(g)
    fly(c, 250, z_ref=2.0)  # 1 s of mission time
    assert g.command(400, 0, 21196).result == M.MAV_RESULT_ACCEPTED  # disarm: both files end
    g.expect_text("disarm: forced in the air")
    assert p.stop() == 0
    kinds, ch = _read_mcap(mc)
    assert kinds == {"/tf": ("protobuf", "foxglove.FrameTransform"), "/pose": ("protobuf", "foxglove.PoseInFrame"),
                     "/state": ("json", "quadftc.state"), "/motors": ("json", "quadftc.motors"),
                     "/setpoint": ("json", "quadftc.setpoint")}
    topic = {d.name: d.data for d in ULog(str(ulg)).data_list}
    sampled = set()
    for name, data in topic.items():
        if name not in _EVENT_TOPICS:
            sampled |= set(data["timestamp"].tolist())
    # one message per channel at every ULog sample time and no other (boot µs -> ns)
    for name in kinds:
        assert sorted(ch[name]) == [t * 1000 for t in sorted(sampled)], name
    assert len(sampled) >= 100  # 10 ms sampling over 1 s of flight
    f32 = np.float32
    gt = topic["vehicle_local_position_groundtruth"]
    for i, ts in enumerate(gt["timestamp"].tolist()):
        tf, state = ch["/tf"][ts * 1000], ch["/state"][ts * 1000]
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "base_link")
        assert tf.timestamp.seconds * 10**9 + tf.timestamp.nanos == ts * 1000
        # NED north/east/down against ENU x/y/z
        assert (gt["x"][i], gt["y"][i], gt["z"][i]) == (f32(tf.translation.y), f32(tf.translation.x),
                                                       f32(-tf.translation.z))
        assert (gt["vx"][i], gt["vy"][i], gt["vz"][i]) == (f32(state["dy"]), f32(state["dx"]), f32(-state["dz"]))
        assert ch["/pose"][ts * 1000].pose.position.z == tf.translation.z == state["z"]
    zs = [ch["/tf"][t].translation.z for t in sorted(ch["/tf"])]
    assert zs[0] == 0.0 and 0.5 < zs[-1] < 2.0  # 1 s into the climb to the hover 2 m up
    w2max = load_airframe("paper").w2_max
    motors = topic["actuator_motors"]
    for i, ts in enumerate(motors["timestamp"].tolist()):
        m = ch["/motors"][ts * 1000]
        assert [motors[f"control[{k}]"][i] for k in range(4)] == [f32(m[f"w2_{k + 1}"] / w2max) for k in range(4)]
        assert [m[f"w2_cap_{k}"] for k in range(1, 5)] == [w2max] * 4  # no fault
    sp = topic["vehicle_local_position_setpoint"]
    for i, ts in enumerate(sp["timestamp"].tolist()):
        s = ch["/setpoint"][ts * 1000]
        assert sp["z"][i] == f32(-s["z_sp"]) == f32(-2.0)
        assert s["vx_sp"] is None  # the timed mission's schedule has no velocity: null, not 0


def test_plant_mcap_is_refused_without_a_ulog(tmp_path):
    import subprocess
    import sys

    from support.processes import child_env

    r = subprocess.run([sys.executable, "-m", "sitl_plant", "--no-log", "--mcap", str(tmp_path / "x.mcap")],
                       capture_output=True, text=True, timeout=60, env=child_env(), cwd=tmp_path)
    assert r.returncode == 2 and "--mcap" in r.stderr and "--no-log" in r.stderr
    assert not (tmp_path / "x.mcap").exists()
