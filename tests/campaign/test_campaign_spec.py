"""The campaign spec: axes by flag name, grids, lists and sampled axes, and errors that name the key."""

import subprocess
import sys
import zlib
from dataclasses import replace

import numpy as np
import pytest

from quadftc.lab.campaign.spec import SpecError, flight_flags, flight_table, parse_spec
from quadftc.lab.campaign.summary import wilson


def test_wilson_interval_matches_hand_computed_values():
    # z = 1.959964, z^2 = 3.841459. 0/10: centre = half = (z^2/20) / (1 + z^2/10) = 0.192073 / 1.384146 = 0.138766
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.277533, abs=5e-6)
    # 5/10: centre 0.5, half = z * sqrt(0.025 + z^2/400) / 1.384146 = 1.959964 * 0.186020 / 1.384146 = 0.263405
    lo, hi = wilson(5, 10)
    assert (lo, hi) == (pytest.approx(0.236595, abs=5e-6), pytest.approx(0.763405, abs=5e-6))
    # 95/100: denom 1.038415, centre = (0.95 + 0.019207) / 1.038415 = 0.933353,
    # half = z * sqrt(0.000475 + 0.0000960365) / 1.038415 = 0.045103
    lo, hi = wilson(95, 100)
    assert (lo, hi) == (pytest.approx(0.888250, abs=5e-6), pytest.approx(0.978456, abs=5e-6))
    assert wilson(10, 10) == (pytest.approx(1 - 0.277533, abs=5e-6), pytest.approx(1.0, abs=1e-12))


def test_grid_and_list_axes_make_every_combination_in_order():
    spec = parse_spec({"base": {"reference": "step", "duration": 20}, "laws": ["cismc", "pid"],
                       "axes": {"gamma": {"from": 0.0, "to": 1.0, "step": 0.25}, "motor": [1, 3],
                                "fault-time": [5, 10.5]}})
    assert spec.n_flights == 2 * 5 * 2 * 2
    cols = flight_table(spec)
    assert cols["gamma"][:5] == [0.0, 0.0, 0.0, 0.0, 0.25]
    assert cols["motor"][:4] == [1, 1, 3, 3] and cols["fault-time"][:4] == [5.0, 10.5, 5.0, 10.5]
    assert cols["law"][19] == "cismc" and cols["law"][20] == "pid"
    assert cols["flight_id"] == list(range(40))
    flags = flight_flags(spec, cols, 7)  # cismc, gamma 0.25, motor 3, fault time 10.5
    assert (flags["gamma"], flags["fault_motor"], flags["fault_time"]) == (0.25, 3, 10.5)
    assert flags["reference"] == "step" and flags["duration"] == 20.0 and flags["airframe"] == "paper"
    assert cols["reference"] == ["step"] * 40  # every input is in the row


def test_uniform_axes_are_reproducible_from_the_spec_alone():
    doc = {"seed": 7, "samples": 4, "axes": {"fault_time": {"uniform": [5, 15]}, "gamma": [0.1, 0.2]}}
    a, b = flight_table(parse_spec(doc)), flight_table(parse_spec(doc))
    assert a == b
    # the documented recipe: PCG64 seeded by SeedSequence(seed, spawn_key=(crc32(name),))
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(7, spawn_key=(zlib.crc32(b"fault_time"),))))
    draws = rng.uniform(5, 15, 4)
    assert a["fault_time"] == [*draws, *draws]  # every cell meets the same draws
    assert a["sample"] == [0, 1, 2, 3, 0, 1, 2, 3]
    assert all(5 <= v <= 15 for v in draws) and len(set(draws)) == 4
    other = flight_table(parse_spec({**doc, "seed": 8}))
    assert other["fault_time"] != a["fault_time"]


@pytest.mark.parametrize(("doc", "message"), [
    ({"axis": {}}, "axis: unknown key; allowed: base, laws, axes, seed, samples"),
    ({"axes": {"gama": [0.1]}}, "axes.gama: 'gama' is not a scenario flag; allowed: aftc_config, airframe,"),
    ({"axes": {"motor": "all"}}, "axes.motor: 'all' is not allowed; allowed: a list, {from, to, step} or"),
    ({"axes": {"reference": ["ramp", "spline"]}}, "axes.reference[1]: 'spline' is not allowed; allowed: "),
    ({"axes": {"gamma": {"from": 0, "to": 1, "step": 0.3}}}, "axes.gamma: step 0.3 does not divide [0, 1]"),
    ({"axes": {"gamma": {"from": 0, "to": 1}}}, "axes.gamma: a grid needs exactly from, to, step; missing step"),
    ({"axes": {"reference": {"uniform": [0, 1]}}}, "axes.reference: uniform needs a real-valued flag"),
    ({"axes": {"motor": [1.5]}}, "axes.motor[0]: 1.5 is not allowed; allowed: a int"),
    ({"laws": ["cismc", "lqr"]}, "laws[1]: 'lqr' is not a known law; allowed: cismc, pid, aftc"),
    ({"base": {"controller": "pid"}}, "base.controller: the law is set by 'laws', not in base"),
    ({"base": {"gamma": 0.2}, "axes": {"gamma": [0.1]}}, "axes.gamma: also set in base"),
    ({"samples": 0}, "samples: 0 is not allowed; allowed: a whole number >= 1"),
])
def test_bad_specs_name_the_key_and_what_is_allowed(doc, message):
    with pytest.raises(SpecError) as exc:
        parse_spec(doc)
    assert str(exc.value).startswith(message)


@pytest.mark.processes
def test_cli_rejects_a_bad_spec_in_one_line_with_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("laws: [cismc]\naxes:\n  fault_motor: [1, 7]\n")
    r = subprocess.run([sys.executable, "-m", "quadftc", "campaign", str(bad), "--dry-run"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "axes.fault_motor=7: --fault-motor: fault motor 7 is out of range; allowed 1, 2, 3, 4" in r.stderr, r.stderr


@pytest.mark.processes
def test_dry_run_counts_the_flights_and_estimates_from_a_calibration(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text("base: {duration: 60}\nlaws: [cismc, pid]\naxes:\n  gamma: {from: 0, to: 1, step: 0.01}\n"
                    "  motor: [1, 2, 3, 4]\n")
    r = subprocess.run([sys.executable, "-m", "quadftc", "campaign", str(spec), "--dry-run", "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    # 404 flights a law (motor and gamma are per-vehicle axes): 256 + 148
    assert lines[0] == "808 flights (2 laws x 101 gamma x 4 motor); 808 cells; 4 chunks of at most 256"
    assert lines[1].startswith("4.848e+07 vehicle-steps if none crashed")  # 808 x 60 s x 1 kHz
    assert "cismc" in lines[1] and "M vehicle-steps/s" in lines[1]
    assert lines[2].startswith("estimate with --engine local: at most ")
    out = tmp_path / "out"  # the command line checks that --out can be written; a dry run writes nothing there
    assert not out.exists() or not any(out.iterdir())


def test_chunks_fill_across_every_axis_the_batch_varies_per_vehicle():
    """The batch kernel flies vehicles with their own faults, world and plant: gamma, motor, onset, seeds and
    mass_scale all share a chunk; an axis that changes the mission (reference) or the length (duration) splits."""
    from quadftc.lab.campaign.spec import flight_table
    from quadftc.lab.campaign.tasks import make_tasks, task_scenarios

    doc = {"base": {"reference": "step", "duration": 5}, "laws": ["cismc", "pid"], "seed": 3,
           "axes": {"gamma": [0.0, 0.5], "motor": [1, 2, 3], "fault_time": [1.0, 2.0], "seeds": 2,
                    "mass_scale": {"uniform": [0.9, 1.1]}}}
    spec = parse_spec(doc)
    cols = flight_table(spec)
    per_law = 2 * 3 * 2 * 2  # 24 flights of each law
    tasks = make_tasks(spec, cols, range(spec.n_flights), 256)
    assert [(t.law, t.size) for t in tasks] == [("cismc", per_law), ("pid", per_law)]
    assert [t.size for t in make_tasks(spec, cols, range(spec.n_flights), 10)] == [10, 10, 4, 10, 10, 4]
    resumed = make_tasks(spec, cols, range(5, spec.n_flights), 256)  # what a resume leaves
    assert [t.flight_ids[0] for t in resumed] == [5, per_law] and resumed[0].size == per_law - 5
    # each vehicle's scenario is the one its row names
    t = tasks[1]
    for fid, sc in zip(t.flight_ids, task_scenarios(t), strict=True):
        assert (sc.fault.gamma, sc.fault.motor, sc.fault.onset_s, sc.world.seed) == (
            cols["gamma"][fid], cols["motor"][fid], cols["fault_time"][fid], cols["seed"][fid])
        assert sc.mismatch.mass_scale == cols["mass_scale"][fid] and sc.controller.law == "pid"
    split = parse_spec({**doc, "base": {}, "axes": {**doc["axes"], "reference": ["step", "ramp"], "duration": [5, 6]}})
    cols = flight_table(split)
    assert [t.size for t in make_tasks(split, cols, range(split.n_flights), 256)] == [per_law] * 8


def test_a_task_stamped_with_another_code_fingerprint_is_refused_by_the_worker():
    from quadftc.lab.campaign.fingerprint import code_fingerprint
    from quadftc.lab.campaign.tasks import make_tasks, run_task

    spec = parse_spec({"base": {"reference": "step", "duration": 0.2}, "laws": ["cismc"], "axes": {"gamma": [0.0]}})
    (task,) = make_tasks(spec, flight_table(spec), [0], 256)
    assert run_task(replace(task, fingerprint=code_fingerprint()))["flight_id"] == [0]
    with pytest.raises(RuntimeError, match=r"another quadftc \(code fingerprint [0-9a-f]{16}, the campaign's 0{16}\)"):
        run_task(replace(task, fingerprint="0" * 16))
