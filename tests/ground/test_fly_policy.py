"""A learned policy's file flies through the real stack (sitl_plant + companion over MAVLink, lockstep) as
``simulate`` flies it, bit for bit."""

from __future__ import annotations

import json

import pytest
from ground_stack import assert_children_gone, compare_with_simulate

from quadftc.learn.envs import QuadEnv
from quadftc.learn.export import random_policy
from quadlaws.policy import save_policy

pytestmark = pytest.mark.processes


def test_fly_a_policy_file_equals_simulate(tracker, tmp_path):
    # a random network of two hidden layers: every part of the forward pass is exercised, and a flight that
    # wanders and crashes is as exact a test of the two paths as one that completes
    path = save_policy(tmp_path / "policy.npz", random_policy(QuadEnv(), hidden=(16, 8), seed=4, scale=0.5))
    argv = ["--controller", str(path), "--duration", "6", "--gamma", "0.3", "--fault-time", "1"]
    out = tmp_path / "fly"
    r = tracker.quadftc(["fly", *argv, "--out", str(out), "--no-plots"], out)
    assert r.code in (0, 1), r.stderr  # 1: the flight did not complete, which is the policy's verdict, not an error
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["law"]["name"] == str(path.resolve())
    assert summary["path"] == "stack" and summary["clock"] == "lockstep"
    assert_children_gone(out)
    compare_with_simulate(out, argv)
