"""The plug-in law interface: the registry, both ways to write a step, the output kinds, gains files, the CLIs."""

import json
import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from companion.commands import CommandError, SetController, parse_command
from quadftc.lab.batch import run_batch
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import fly, simulate
from quadlaws.bumpless import bumpless_switch
from quadlaws.controller import C_CLIP_W2, C_USAT, C_W2, O_REF, O_UCMD, O_W2, Controller, ControllerConfig
from quadlaws.gains import GainsError
from quadlaws.law import LawContext
from quadlaws.registry import get_law, law_names
from quadrotor.airframe import load_airframe
from quadrotor.fault import Fault

ROOT = Path(__file__).resolve().parents[1]



@pytest.fixture(scope="module")
def law_file() -> Path:
    return ROOT / "tests" / "law_files" / "my_laws.py"  # a fixed path: numba's cache of it survives the session


def run_cli(*args: str, module: str = "quadftc") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


def test_the_built_in_laws_are_registered_through_the_entry_point_group():
    eps = {ep.name: ep for ep in entry_points(group="quadftc.laws")}
    for name in ("cismc", "pid", "aftc"):
        assert eps[name].value == f"quadlaws.builtin_laws:{name.upper()}"
        assert eps[name].dist.metadata["Name"] == "quadftc"
        law = get_law(name)
        assert law.name == name and law.compiled and law.output == "u"
        assert law.source.startswith("quadftc ")
    assert law_names()[:3] == ["cismc", "pid", "aftc"]
    assert get_law("aftc").allocate is not None and get_law("cismc").allocate is None


def test_the_python_class_and_the_compiled_kernel_fly_the_same_flight_bit_for_bit(law_file):
    base = Scenario(duration_s=6.0, fault=Fault.hard_over(1, 0.3, 3.0))
    a = fly(base.with_controller(f"{law_file}:COMPILED"))
    b = simulate(base.with_controller(f"{law_file}:PyPd"))
    assert np.array_equal(a.data.table(), b.data.table(), equal_nan=True)
    assert b.summary["completed"] and b.summary["rms_position_error_m"] < 0.1
    assert b.summary["settings"]["law"]["kind"] == "python"
    # the framework kept the compiled law's state: one count per control period
    assert a.controller.law_state.tolist() == [6.0 * 250]


def test_a_python_law_sweeps_one_vehicle_at_a_time_with_simulates_verdicts(law_file):
    sc = Scenario(duration_s=3.0, fault=Fault.hard_over(1, 0.0, 1.0)).with_controller(f"{law_file}:PyPd")
    gammas = np.array([0.2, 0.95])
    acc = run_batch(sc, gammas)
    for g, row in zip(gammas, acc, strict=True):
        assert np.array_equal(row, fly(sc.with_gamma(float(g)), record=False).acc, equal_nan=True)
    compiled = run_batch(sc.with_controller(f"{law_file}:COMPILED"), gammas)  # the batch kernel of this law
    assert np.array_equal(acc, compiled, equal_nan=True)
    # a step that allocates: compiled on its own with reference counting, then called from the borrowing loop
    allocating = run_batch(sc.with_controller(f"{law_file}:ALLOCATING"), gammas)
    assert np.array_equal(acc, allocating, equal_nan=True)


def test_a_law_that_outputs_w2_bypasses_the_filter_and_the_mixer(law_file):
    af = load_airframe("paper")
    r = simulate(Scenario(duration_s=2.0).with_controller(f"{law_file}:Hover"))
    hover = af.m * af.g / (4.0 * af.b)
    assert np.all(r.data.w2_cmd[:-1] == hover)  # from the first period: no filter ramps it up
    # u is what the motors give (Eq. 2): F = b sum w^2 = m g, no torque
    np.testing.assert_allclose(r.data.u_cmd[:-1, 0], af.m * af.g, rtol=1e-12)
    np.testing.assert_allclose(r.data.u_cmd[:-1, 1:], 0.0, atol=1e-12)
    assert np.array_equal(r.data.u_sat[:-1], r.data.u_cmd[:-1])
    # symmetric thrust equal to the weight: the vehicle neither moves nor tilts; the height drifts only by the
    # float32 of the wire (relative 6e-8 of the thrust): |z - z0| <= g 6e-8 t^2 / 2 = 1.2e-6 m after 2 s
    assert np.all(r.data.x[:, [0, 2, 6, 8]] == 0.0)
    assert np.max(np.abs(r.data.x[:, 10] - r.data.x[0, 10])) < 1.2e-6


@pytest.mark.processes
def test_gains_files_are_read_into_the_dataclass_and_written_whole(law_file, tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("kp: 1.5\nmode: other\n")
    r = simulate(Scenario(duration_s=1.0).with_controller(f"{law_file}:COMPILED", str(good)))
    assert r.summary["settings"]["gains"] == {"kp": 1.5, "kd": 2.8, "katt": 100.0, "datt": 20.0, "mode": "other"}
    law = get_law(f"{law_file}:COMPILED")
    ctx = LawContext(load_airframe("paper"), ControllerConfig(), 0.004)
    for text, message in [("kp: 11\n", "kp = 11.0 is out of range; allowed [0, 10]"),
                          ("kq: 1\n", "unknown key 'kq'; allowed: kp, kd, katt, datt, mode"),
                          ("kd: fast\n", "kd = 'fast' is not allowed; allowed: a finite number"),
                          ("mode: wild\n", "mode = 'wild' is not known; allowed: plain, other")]:
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(GainsError, match=re.escape(message)):
            law.read_gains(str(bad), ctx)
    bad = tmp_path / "bad.yaml"
    bad.write_text("kp: 11\n")
    r = run_cli("simulate", "--controller", f"{law_file}:COMPILED", "--gains", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert f"{bad}: kp = 11.0 is out of range; allowed [0, 10]" in r.stderr
    r = run_cli("simulate", "--controller", "cismc", "--gains", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "channel 'x' is missing" in r.stderr


@pytest.mark.processes
@pytest.mark.parametrize("command", ["simulate", "sweep", "fly", "compare", "laws"])
def test_an_unknown_law_is_one_line_listing_the_registered_ones(command, tmp_path):
    args = ["--controller", "lqr"] if command == "laws" else ["--controller", "cismc,lqr", "--out", str(tmp_path)]
    r = run_cli(command, *args)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1, r.stderr
    assert f"quadftc {command}: --controller 'lqr' is not known; allowed: cismc, pid, aftc" in r.stderr
    assert "path/to/file.py:OBJECT" in r.stderr


@pytest.mark.processes
def test_the_companion_refuses_an_unknown_law_in_one_line():
    r = run_cli("--controller", "lqr", module="companion")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("companion: --controller 'lqr' is not known; allowed: cismc, pid, aftc")


@pytest.mark.processes
def test_quadftc_laws_lists_source_and_gains_schema(law_file):
    r = run_cli("laws", "--json")
    assert r.returncode == 0, r.stderr
    rows = {row["name"]: row for row in json.loads(r.stdout)}
    assert rows["aftc"]["source"].startswith("quadftc ") and rows["aftc"]["state_size"] == 60
    assert set(rows["aftc"]["hooks"]) == {"allocate", "bumpless", "esc_period_us", "report", "status"}
    assert rows["cismc"]["default_gains"].endswith("configs/controllers/cismc.yaml")
    r = run_cli("laws", "--controller", f"{law_file}:COMPILED")
    assert r.returncode == 0, r.stderr
    assert f"source: file {law_file}" in r.stdout
    assert "gains.kp: float = 2.0, allowed (0.0, 10.0)" in r.stdout


def test_mqtt_set_controller_takes_a_registered_law_and_never_a_file(law_file):
    assert parse_command('{"cmd":"set_controller","law":"aftc"}')[0] == SetController("aftc", None)
    with pytest.raises(CommandError, match=r"law = 'lqr' is not known; allowed: cismc, pid, aftc"):
        parse_command('{"cmd":"set_controller","law":"lqr"}')
    with pytest.raises(CommandError, match="is not known"):
        parse_command(json.dumps({"cmd": "set_controller", "law": f"{law_file}:COMPILED"}))


def _switch_to(law: str) -> tuple[Controller, Controller]:
    from quadrotor.geodetic import Home
    from quadrotor.physics import Vehicle
    from quadrotor.wire import measure

    af = load_airframe("paper")
    home = Home()
    sched = Scenario().schedule()
    v = Vehicle(af)
    old = Controller(af, sched, ControllerConfig(law="cismc"), dt=0.004)
    for k in range(250):
        v.step(old.update(k * 0.004, measure(v.x, "standard", home))[O_W2:O_W2 + 4])
    new = Controller(af, sched, ControllerConfig(law=law), dt=0.004)
    new.state[:] = 7.0  # whatever it held before
    bumpless_switch(old, new, 1.0, measure(v.x, "standard", home))
    return old, new


def test_a_python_laws_bumpless_hook_is_told_the_filter_state_and_its_first_command_takes_it_over(law_file):
    """Mid-flight switch cismc -> a Python law with a bumpless(t, x, u_sat) method: reset first, then the hook with
    the switch's time, measured state and the old law's filter state; the law's first command then equals that
    state, so the filter and the motors do not move. The same law without the hook commands its raw PD (Eq. by
    hand below) and the motors jump."""
    from quadrotor.geodetic import Home
    from quadrotor.physics import Vehicle
    from quadrotor.wire import measure

    af = load_airframe("paper")
    home = Home()
    sched = Scenario().schedule()
    v = Vehicle(af)
    old = Controller(af, sched, ControllerConfig(law="cismc"), dt=0.004)
    for k in range(750):  # 3 s along the ramp to the first waypoint: every channel busy
        v.step(old.update(k * 0.004, measure(v.x, "standard", home))[O_W2:O_W2 + 4])
    t, xm = 3.0, measure(v.x, "standard", home)
    u_sat, w2_old = old.state[C_USAT:C_USAT + 4].copy(), old.out[O_W2:O_W2 + 4].copy()
    new = Controller(af, sched, ControllerConfig(law=f"{law_file}:PyPdBumpless"), dt=0.004)
    plain = Controller(af, sched, ControllerConfig(law=f"{law_file}:PyPd"), dt=0.004)
    new.impl.calls.clear()
    bumpless_switch(old, new, t, xm)
    bumpless_switch(old, plain, t, xm)
    (reset,), (name, t_hook, x_hook, u_hook) = new.impl.calls
    assert (reset, name, t_hook) == ("reset", "bumpless", t)
    assert np.array_equal(x_hook, xm) and np.array_equal(u_hook, u_sat)

    raw = plain.update(t, xm).copy()
    ref = raw[O_REF:O_REF + 10]
    kp, kd, katt, datt = 2.0, 2.8, 100.0, 20.0  # tests/law_files/my_laws.py Gains defaults
    az = ref[8] + kp * (ref[2] - xm[10]) + kd * (ref[5] - xm[11])
    ay = ref[7] + kp * (ref[1] - xm[8]) + kd * (ref[4] - xm[9])
    assert raw[O_UCMD] == af.m * (af.g + az)
    assert raw[O_UCMD + 1] == af.Ix * (katt * (-ay / af.g - xm[0]) - datt * xm[1])
    assert np.abs(raw[O_UCMD:O_UCMD + 4] - u_sat).max() > 1e-3  # without the hook the command jumps
    assert np.abs(raw[O_W2:O_W2 + 4] - w2_old).max() > 0.1  # (the saturation filter bounds the jump)

    out = new.update(t, xm).copy()
    assert np.allclose(out[O_UCMD:O_UCMD + 4], u_sat, rtol=1e-12, atol=1e-15)  # raw + (u_sat - raw)
    assert np.allclose(out[O_W2:O_W2 + 4], w2_old, rtol=1e-9)  # the filter held still: the motors did not move
    offset = u_sat - raw[O_UCMD:O_UCMD + 4]
    assert np.array_equal(new.impl.offset, offset)
    # the offset stays on, as an integrator set at the switch would
    nxt = plain.update(t + 0.004, xm)[O_UCMD:O_UCMD + 4] + offset
    assert np.array_equal(new.update(t + 0.004, xm)[O_UCMD:O_UCMD + 4], nxt)


def test_the_switch_hands_over_the_filter_and_motor_state_and_resets_the_law(law_file):
    old, new = _switch_to(f"{law_file}:COMPILED")
    assert np.array_equal(new.state[C_USAT:C_W2 + 4], old.state[C_USAT:C_W2 + 4])
    assert new.state[C_CLIP_W2] == old.state[C_CLIP_W2] and new.law_state.tolist() == [0.0]
    assert np.array_equal(new.out, old.out)
    _, py = _switch_to(f"{law_file}:PyPd")
    assert np.array_equal(py.state[C_USAT:C_W2 + 4], old.state[C_USAT:C_W2 + 4])
    assert py.update(1.0, np.zeros(12))[O_UCMD] > 0.0

