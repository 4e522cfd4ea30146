"""Mission download against a scripted vehicle, MQTT command validation, the bumpless switch, config parsing."""

from __future__ import annotations

import asyncio
from typing import ClassVar

import aiomqtt
import numpy as np
import pytest
from companion_stack import square_items

from companion import mqtt_bridge
from companion.commands import ClearFault, CommandError, Disarm, InjectFault, SetController, parse_command
from companion.mission_download import MissionDownloader, MissionDownloadError
from companion.mqtt_bridge import MqttBridge, MqttConfig, MqttConfigError
from mavframe.dialect import mavlink
from mavframe.mission_protocol import Timeouts
from quadlaws.bumpless import bumpless_switch
from quadlaws.controller import C_USAT, O_UCMD, Controller, ControllerConfig
from quadrotor.airframe import load_airframe
from quadrotor.geodetic import Home
from quadrotor.mission import schedule_from_items
from quadrotor.physics import Vehicle
from quadrotor.wire import measure

HOME = Home()
VEHICLE = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def from_vehicle(msg):
    return VEHICLE.parse_buffer(msg.pack(VEHICLE))[0]


class ScriptedVehicle:
    """Answers the download requests as the mission protocol says; can drop chosen requests."""

    def __init__(self, items, drop_item_requests=(), drop_list_requests=0, ack_error_at=None):
        self.items = items
        self.drop = {s: n for s, n in drop_item_requests}
        self.drop_list = drop_list_requests
        self.ack_error_at = ack_error_at
        self.seen: list[str] = []
        self.downloader: MissionDownloader | None = None

    def send(self, msg):
        self.seen.append(f"{msg.get_type()}:{getattr(msg, 'seq', '')}")
        loop = asyncio.get_running_loop()
        t = msg.get_type()
        if t == "MISSION_REQUEST_LIST":
            if self.drop_list > 0:
                self.drop_list -= 1
                return
            reply = mavlink.MAVLink_mission_count_message(255, 191, len(self.items), 0)
        elif t == "MISSION_REQUEST_INT":
            if self.ack_error_at == msg.seq:
                reply = mavlink.MAVLink_mission_ack_message(255, 191, mavlink.MAV_MISSION_ERROR, 0)
            elif self.drop.get(msg.seq, 0) > 0:
                self.drop[msg.seq] -= 1
                return
            else:
                it = self.items[msg.seq]
                if msg.seq == 2:  # a duplicate of an earlier item first: must be ignored
                    loop.call_soon(self.downloader.feed, from_vehicle(self._item(self.items[1])))
                reply = self._item(it)
        else:
            return
        loop.call_soon(self.downloader.feed, from_vehicle(reply))

    @staticmethod
    def _item(it):
        return mavlink.MAVLink_mission_item_int_message(255, 191, it.seq, it.frame, it.command, it.current,
                                                        it.autocontinue, it.param1, it.param2, it.param3,
                                                        it.param4, it.x, it.y, it.z, 0)


FAST = Timeouts(default_s=0.05, item_s=0.02, retries=5)  # where only the end counts: a bounded failure
# Where every message is counted, no answer may be late by the download's clock: the scripted vehicle answers in
# the next loop iteration, but a busy machine can stall the test longer than 20 ms (a spurious re-request once
# broke the clean exchange's sequence). A timeout only costs its time when the vehicle really drops a request.
PATIENT = Timeouts(default_s=0.5, item_s=0.25, retries=5)
CLEAN = Timeouts(default_s=10.0, item_s=10.0, retries=5)


def run_download(vehicle, timeouts=FAST):
    async def go():
        d = MissionDownloader(vehicle.send, 1, 1, timeouts)
        vehicle.downloader = d
        return await d.download(), d

    return asyncio.run(go())


def test_download_gives_the_items_bit_for_bit_and_acks():
    items = square_items(HOME)
    v = ScriptedVehicle(items)
    got, _ = run_download(v, CLEAN)
    assert got == items
    np.testing.assert_array_equal(schedule_from_items(got, HOME).points, schedule_from_items(items, HOME).points)
    assert v.seen == ["MISSION_REQUEST_LIST:", *[f"MISSION_REQUEST_INT:{i}" for i in range(5)], "MISSION_ACK:"]


def test_lost_requests_are_re_sent_until_answered():
    v = ScriptedVehicle(square_items(HOME), drop_item_requests=[(3, 2)], drop_list_requests=1)
    got, d = run_download(v, PATIENT)
    assert len(got) == 5
    assert v.seen.count("MISSION_REQUEST_LIST:") == 2 and v.seen.count("MISSION_REQUEST_INT:3") == 3
    assert d.timeouts_seen == 3


def test_download_fails_after_the_retries_and_on_an_error_ack():
    with pytest.raises(MissionDownloadError,
                       match=r"mission item 1 did not arrive after MISSION_REQUEST_INT was sent 6 times"):
        run_download(ScriptedVehicle(square_items(HOME), drop_item_requests=[(1, 99)]))
    with pytest.raises(MissionDownloadError, match="MAV_MISSION_ERROR"):
        run_download(ScriptedVehicle(square_items(HOME), ack_error_at=2))


def test_a_download_cancelled_as_its_answer_arrives_is_cancelled():
    """The daemon stops by cancelling its tasks. An answer already queued when the cancellation comes must not
    swallow it (Python 3.11's asyncio.wait_for returned the answer and dropped the cancellation: the download loop
    went on, and the daemon outlived its SIGTERM until it was killed)."""

    async def go():
        d = MissionDownloader(lambda msg: None, 1, 1, FAST)
        task = asyncio.create_task(d.download())
        for _ in range(3):  # the task is now waiting for MISSION_COUNT
            await asyncio.sleep(0)
        assert d.active
        assert d.feed(from_vehicle(mavlink.MAVLink_mission_count_message(255, 191, 5, 0)))
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert not d.active

    asyncio.run(go())


def test_commands_parse_and_malformed_ones_name_the_problem():
    assert parse_command(b'{"cmd":"inject_fault","motor":1,"gamma":0.5,"onset_s":10}') == \
        (InjectFault(1, 0.5, 10.0, "hard-over"), None)
    # every kind of the plant's fault model, with its ramp and stuck level
    assert parse_command(b'{"cmd":"inject_fault","motor":2,"gamma":0,"kind":"stuck","level":0.6,"ramp_s":1}') == \
        (InjectFault(2, 0.0, None, "stuck", 1.0, 0.6), None)
    assert parse_command('{"cmd":"clear_fault","id":7}') == (ClearFault(), 7)
    assert parse_command('{"cmd":"set_controller","law":"pid"}')[0] == SetController("pid", None)
    assert parse_command('{"cmd":"disarm","force":true}')[0] == Disarm(True)
    bad = {
        b"not json": "not valid JSON",
        b"[1, 2]": "must be a JSON object",
        b'{"cmd":"fly_to_moon"}': "cmd = 'fly_to_moon' is not known; allowed: inject_fault",
        b'{"cmd":"inject_fault","motor":5,"gamma":0.5}': "motor = 5 is out of range; allowed 1, 2, 3, 4",
        b'{"cmd":"inject_fault","motor":1,"gamma":1.5}': r"gamma = 1.5 is out of range; allowed \[0, 1\]",
        b'{"cmd":"inject_fault","motor":1}': "needs 'gamma'",
        b'{"cmd":"inject_fault","motor":1,"gamma":0.1,"kind":"jammed"}': "kind = 'jammed' is not known",
        b'{"cmd":"inject_fault","motor":1,"gamma":0.1,"level":2}': r"level = 2 is out of range; allowed \[0, 1\]",
        b'{"cmd":"set_controller","law":"lqr"}': "law = 'lqr' is not known; allowed: cismc, pid",
        b'{"cmd":"clear_fault","motor":1}': "unknown field",
        b'{"cmd":"disarm","force":"yes"}': "must be true or false",
        b"\xff\xfe": "not UTF-8",
        b'{"cmd":"inject_fault","motor":1,"gamma":NaN}': "finite number",
    }
    for payload, message in bad.items():
        with pytest.raises(CommandError, match=message):
            parse_command(payload)


def fly_and_switch(first: str, second: str, k_switch: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    af = load_airframe("paper")
    sched = schedule_from_items(square_items(HOME), HOME)
    v = Vehicle(af)
    c = Controller(af, sched, ControllerConfig(law=first), dt=0.004)
    for k in range(k_switch):
        v.step(c.update(k * 0.004, measure(v.x, "standard", HOME))[8:12])
    t = k_switch * 0.004
    xm = measure(v.x, "standard", HOME)
    u_sat = c.state[C_USAT:C_USAT + 4].copy()
    new = Controller(af, sched, ControllerConfig(law=second), dt=0.004)
    bumpless_switch(c, new, t, xm)
    return new.update(t, xm)[O_UCMD:O_UCMD + 4].copy(), u_sat


def test_bumpless_switch_pid_to_cismc_commands_what_the_filter_holds():
    u_cmd, u_sat = fly_and_switch("pid", "cismc")
    np.testing.assert_allclose(u_cmd, u_sat, rtol=0, atol=1e-9)


def test_bumpless_switch_cismc_to_pid_matches_the_channels_that_have_an_integrator():
    u_cmd, u_sat = fly_and_switch("cismc", "pid")
    # Table 4: z and psi have kI != 0; phi/theta (kI = 0) have nothing to adjust
    np.testing.assert_allclose(u_cmd[[0, 3]], u_sat[[0, 3]], rtol=0, atol=1e-9)
    assert abs(u_cmd[1] - u_sat[1]) < 0.05  # small anyway in steady hover


def test_mqtt_urls():
    c = MqttConfig.from_url("mqtt://alice:s%40cret@broker.local:1884")
    assert (c.host, c.port, c.username, c.password, c.tls) == ("broker.local", 1884, "alice", "s@cret", False)
    assert MqttConfig.from_url("mqtts://broker").port == 8883
    assert MqttConfig.from_url("mqtt://localhost").port == 1883
    for bad, msg in {"http://x": "scheme", "mqtt://": "no host", "mqtt://h:99999": "port"}.items():
        with pytest.raises(MqttConfigError, match=msg):
            MqttConfig.from_url(bad)


class _ClientWhoseDisconnectFails:
    """Stands in for aiomqtt.Client: connects, subscribes, never delivers a message, and on leaving waits its
    ``timeout`` for a disconnect that never comes, then raises MqttError("Operation timed out"), as aiomqtt does."""

    made: ClassVar[list[_ClientWhoseDisconnectFails]] = []

    def __init__(self, *_a, timeout: float = 5.0, **_kw) -> None:
        self.timeout = timeout
        self.waited: float | None = None
        self.made.append(self)

    async def __aenter__(self) -> _ClientWhoseDisconnectFails:
        if len(self.made) > 1:  # ends the run loop, so a bridge that reconnects fails the test instead of hanging
            raise RuntimeError("the bridge connected again after it was cancelled")
        return self

    async def __aexit__(self, *exc) -> None:
        self.waited = self.timeout
        await asyncio.sleep(self.timeout)
        raise aiomqtt.MqttError("Operation timed out")

    async def subscribe(self, *_a, **_kw) -> None:
        return None

    async def publish(self, *_a, **_kw) -> None:
        return None

    @property
    def messages(self):
        async def never():
            await asyncio.Event().wait()
            yield None
        return never()


def test_a_stopping_bridge_leaves_within_the_disconnect_bound_and_does_not_reconnect(monkeypatch):
    """A CI run saw the companion outlive its SIGTERM by more than 5 s while leaving the broker. The bridge bounds
    that wait (DISCONNECT_WAIT_S) and, once cancelled, does not reconnect when the disconnect fails."""
    _ClientWhoseDisconnectFails.made.clear()
    monkeypatch.setattr(mqtt_bridge.aiomqtt, "Client", _ClientWhoseDisconnectFails)

    async def scenario() -> None:
        bridge = MqttBridge(MqttConfig.from_url("mqtt://127.0.0.1:1"), 1, lambda _data: None)
        task = asyncio.create_task(bridge.run())
        for _ in range(200):
            if bridge.connected:
                break
            await asyncio.sleep(0.005)
        assert bridge.connected
        task.cancel()
        done, _ = await asyncio.wait({task}, timeout=10.0)
        assert done, "the bridge was still running 10 s after its cancel"
        assert task.cancelled(), task.exception()

    asyncio.run(scenario())
    assert len(_ClientWhoseDisconnectFails.made) == 1
    assert _ClientWhoseDisconnectFails.made[0].waited == mqtt_bridge.DISCONNECT_WAIT_S
