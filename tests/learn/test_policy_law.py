"""A policy file as a control law: its forward pass against numpy's, its refusals, and its flights in simulate, the
batch sweep and a campaign, which must agree bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadftc.lab.batch import run_batch
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import fly
from quadftc.learn.envs import QuadEnv
from quadftc.learn.export import pd_policy, policy_for, random_policy
from quadlaws.controller import ControllerConfig
from quadlaws.law import LawError
from quadlaws.policy import load_policy_file, save_policy
from quadlaws.registry import canonical, get_law, label

REPO = Path(__file__).resolve().parents[2]


def _numpy_forward(policy, obs):
    v = np.clip((obs - policy.obs_mean) / policy.obs_scale, -policy.obs_clip, policy.obs_clip) \
        if policy.obs_clip > 0 else (obs - policy.obs_mean) / policy.obs_scale
    for i, (w, b) in enumerate(zip(policy.weights, policy.biases, strict=True)):
        v = w @ v + b
        if i < len(policy.weights) - 1:
            v = np.tanh(v) if policy.activation == "tanh" else np.maximum(v, 0.0)
        elif policy.output_activation == "tanh":
            v = np.tanh(v)
    return v


@pytest.mark.parametrize("activation,output,clip", [("tanh", "identity", 0.0), ("relu", "tanh", 2.0)])
def test_the_compiled_forward_pass_is_the_networks(activation, output, clip):
    env = QuadEnv()
    rng = np.random.default_rng(3)
    base = random_policy(env, hidden=(32, 16), seed=1, activation=activation)
    policy = policy_for(env, base.weights, base.biases, obs_mean=rng.normal(size=38),
                        obs_scale=rng.uniform(0.5, 2.0, 38), obs_clip=clip, activation=activation,
                        output_activation=output)
    for _ in range(20):
        obs = rng.normal(0.0, 3.0, 38)
        np.testing.assert_allclose(policy.act(obs), _numpy_forward(policy, obs), rtol=1e-12, atol=1e-12)


def test_a_policy_file_round_trips_and_a_bad_one_is_refused_naming_what_is_wrong(tmp_path):
    env = QuadEnv()
    policy = random_policy(env, hidden=(8,), seed=2)
    path = save_policy(tmp_path / "p.npz", policy)
    back = load_policy_file(path)
    assert np.array_equal(back.vector(), policy.vector())
    law = get_law(str(path))
    assert law.name == canonical(str(path)) == str(path.resolve()) and label(str(path)) == "p"
    assert law.compiled and law.output == "u" and law.n_state == policy.n_state
    good = dict(np.load(path))
    bad = {k: v for k, v in good.items() if k != "W0"}
    np.savez(tmp_path / "no_w0.npz", **bad)
    with pytest.raises(LawError, match="missing W0"):
        load_policy_file(tmp_path / "no_w0.npz")
    np.savez(tmp_path / "shape.npz", **{**good, "W1": good["W1"][:, :3]})
    with pytest.raises(LawError, match=r"layer 1: W1 \(4, 3\)"):
        load_policy_file(tmp_path / "shape.npz")
    with pytest.raises(LawError, match="does not exist"):
        get_law(str(tmp_path / "absent.npz"))


def test_the_pd_policy_flies_the_hover_as_its_gains_promise(tmp_path):
    """A hand-derived linear policy, through the law: it takes off and holds 2 m over home within a centimetre."""
    env = QuadEnv(scenario={"mission": str(REPO / "missions" / "hover.waypoints"), "duration": 20.0})
    path = save_policy(tmp_path / "pd.npz", pd_policy(env))
    flight = fly(env.fleet.base.with_controller(str(path)), record=True)
    xyz = flight.data.table()[-1, [7, 9, 11]]
    assert np.linalg.norm(xyz - [0.0, 0.0, 2.0]) < 0.01
    assert flight.acc[5] == 0.0  # A_CRASH: none


@pytest.mark.processes
def test_simulate_flies_a_policy_file_from_the_command_line(tmp_path):
    env = QuadEnv()
    path = save_policy(tmp_path / "pd.npz", pd_policy(env))
    out = tmp_path / "sim"
    r = subprocess.run([sys.executable, "-m", "quadftc", "simulate", "--controller", str(path), "--duration", "12",
                        "--gamma", "0.2", "--out", str(out), "--no-plots"], cwd=REPO, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["settings"]["law"]["name"] == str(path.resolve())
    assert summary["settings"]["law"]["kind"] == "compiled"


def test_a_policy_sweeps_in_the_batch_with_simulates_verdicts(tmp_path):
    env = QuadEnv()
    path = save_policy(tmp_path / "pd.npz", pd_policy(env))
    sc = Scenario(controller=ControllerConfig(law=str(path)), duration_s=12.0, fault=Scenario().fault)
    gammas = np.array([0.0, 0.3, 0.6])
    rows = run_batch(sc.with_gamma(0.0), gammas)
    for g, row in zip(gammas, rows, strict=True):
        assert np.array_equal(row, fly(sc.with_gamma(float(g)), record=False).acc)


def test_a_campaign_spec_takes_a_policy_file_among_its_laws(tmp_path, monkeypatch):
    from quadftc.lab.campaign.spec import SpecError, parse_spec

    path = save_policy(tmp_path / "pd.npz", pd_policy(QuadEnv()))
    monkeypatch.chdir(tmp_path)
    spec = parse_spec({"laws": ["pd.npz", "cismc"], "axes": {"gamma": [0.0, 0.3]}})
    assert spec.laws == (str(path.resolve()), "cismc")  # the absolute path, as it travels to the workers
    with pytest.raises(SpecError, match=r"laws\[0\]: .*does not exist"):
        parse_spec({"laws": ["absent.npz"]})
