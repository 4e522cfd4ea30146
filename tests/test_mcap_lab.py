"""``quadftc simulate --mcap`` / ``export --mcap``: an MCAP that mcap's own reader opens, with Foxglove's well-known
protobuf schemas (decoded here from the schema the file carries, not from our code) and every flight.csv column as
plottable JSON, equal to the rows."""

from __future__ import annotations

import json
import math

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from quadftc.cli import main as quadftc
from quadftc.lab.flight_data import STATE_COLUMNS, FlightData
from quadrotor.frames import quaternion_from_euler


def decoder(schema):  # the message class the file's own FileDescriptorSet describes
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def test_simulate_mcap_opens_with_foxglove_schemas_and_the_rows(tmp_path):
    out, path = tmp_path / "sim", tmp_path / "sim.mcap"
    assert quadftc(["simulate", "--duration", "3", "--gamma", "0.2", "--fault-time", "1", "--no-plots",
                    "--out", str(out), "--mcap", str(path)]) == 0
    data = FlightData.load_csv(out / "flight.csv")
    n = len(data.t)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        assert {t: (c.message_encoding, s.name, s.encoding) for t, (c, s) in topics.items() if
                c.message_encoding == "protobuf"} == {
            "/tf": ("protobuf", "foxglove.FrameTransform", "protobuf"),
            "/pose": ("protobuf", "foxglove.PoseInFrame", "protobuf"),
            "/scene": ("protobuf", "foxglove.SceneUpdate", "protobuf")}
        assert {t for t, (c, _) in topics.items() if c.message_encoding == "json"} == {
            "/state", "/reference", "/control", "/motors"}
        classes = {s.id: decoder(s) for _, s in topics.values() if s.encoding == "protobuf"}
        by_topic: dict[str, list] = {t: [] for t in topics}
        for schema, channel, message in reader.iter_messages():
            if schema.encoding == "protobuf":
                by_topic[channel.topic].append((message.log_time, classes[schema.id].FromString(message.data)))
            else:
                js = json.loads(schema.data)
                body = json.loads(message.data)
                assert set(body) == set(js["required"])  # every field the schema names, nothing else
                assert all(v is None or isinstance(v, float) for v in body.values())
                by_topic[channel.topic].append((message.log_time, body))
    assert summary.statistics.message_count == sum(len(v) for v in by_topic.values())
    tf = by_topic["/tf"]
    assert len(tf) == n and [t for t, _ in tf] == [round(tk * 1e6) * 1000 for tk in data.t]
    for k in (0, n // 2, n - 1):
        m = tf[k][1]
        assert (m.parent_frame_id, m.child_frame_id) == ("world", "base_link")
        assert (m.translation.x, m.translation.y, m.translation.z) == (data.x[k, 6], data.x[k, 8], data.x[k, 10])
        q = quaternion_from_euler(data.x[k, 0], data.x[k, 2], data.x[k, 4])
        assert (m.rotation.w, m.rotation.x, m.rotation.y, m.rotation.z) == q
        assert by_topic["/pose"][k][1].pose.position.z == data.x[k, 10]
    state = by_topic["/state"]
    for k in (1, n - 2):
        assert [state[k][1][c] for c in STATE_COLUMNS] == data.x[k].tolist()
    motors = by_topic["/motors"]
    assert motors[-1][1]["w2_1"] is None and math.isnan(data.w2[-1, 0])  # the closing row: no motors
    assert motors[10][1]["w2_cap_1"] == data.w2_cap[10, 0]
    scene = by_topic["/scene"]
    assert len(scene) == 3000 // 100 + 1  # 10 Hz of 3 s, both ends
    last = scene[-1][1]
    ids = [e.id for e in last.entities]
    assert ids[:2] == ["vehicle", "trail"] and len(last.entities[0].arrows) == 4
    assert len(last.entities[1].lines[0].points) == len(scene)
    assert np.isclose(last.entities[1].lines[0].points[-1].z, data.x[-1, 10])
    # export of the same directory: the same messages
    assert quadftc(["export", str(out), "--mcap"]) == 0
    with open(out / "export.mcap", "rb") as f:
        again = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]
    with open(path, "rb") as f:
        first = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]
    assert again == first
