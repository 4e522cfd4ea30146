"""The vehicle-step kernels are compiled without numba's reference counting (quadrotor.jit.borrowing_kernel), an
option numba uses in its own tests but does not document. Compiled with and without it, the same flight must come
out bit for bit: that is what the batch's speed rests on, and what a numba upgrade could break."""

from __future__ import annotations

import numpy as np
import pytest

from quadrotor.airframe import load_airframe
from quadrotor.crash import CrashCriteria
from quadrotor.fault import Fault, fault_vector
from quadrotor.jit import JIT_ENABLED
from quadrotor.mixer import mixer_matrix
from quadrotor.model import N_STATE, model_params
from quadrotor.motors import MotorDynamics
from quadrotor.physics import Timing, advance_world
from quadrotor.wind import Wind
from quadrotor.world import World, new_world_state

pytestmark = pytest.mark.skipif(not JIT_ENABLED, reason="QUADFTC_JIT=0: nothing is compiled, so nothing to compare")


def _fly(step, periods: int) -> np.ndarray:
    """A climbing vehicle in turbulence with a ramped hard-over and lagging motors: the kernels' branches all run."""
    af = load_airframe("paper")
    timing = Timing()
    world = World(seed=7, wind=Wind(speed=4.0, direction_deg=30.0, turbulence="moderate"),
                  motors=MotorDynamics(tau_s=0.02, rate_limit=50.0))
    fault = fault_vector((Fault(kind="hard-over", motor=1, gamma=0.3, onset_s=0.05, ramp_s=0.1),), world.seed)
    wv = world.vector(timing.period_us, timing.substeps, af.w2_max)
    x, status, w2a, w2c = np.zeros(N_STATE), np.zeros(3), np.zeros(4), np.zeros(4)
    k, wst = np.zeros((6, N_STATE)), new_world_state()
    w2 = np.array([1.02, 1.01, 1.03, 0.99]) * af.hover_w2 * 1.2
    rows = []
    for n in range(periods):
        step(x, w2, float(n * timing.period_us), float(timing.period_us), timing.substeps, model_params(af),
             mixer_matrix(af), af.w2_max, fault, CrashCriteria().vector(), status, w2a, w2c, k, wv, wst)
        rows.append(np.concatenate([x, w2a, wst]))
    return np.array(rows)


def test_kernels_without_reference_counting_fly_the_same_bits_as_with_it():
    import numba

    counted = numba.njit(advance_world.py_func)  # the same source, numba's default (reference counting on)
    assert advance_world.targetoptions.get("_nrt") is False
    a, b = _fly(advance_world, 200), _fly(counted, 200)
    assert a[-1, 10] > 0.1  # it flew: the take-off, wind and fault branches ran
    assert np.array_equal(a.view(np.int64), b.view(np.int64))
