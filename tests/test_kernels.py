"""The vehicle-step kernels are compiled without numba's reference counting (quadrotor.jit.borrowing_kernel), an
option numba uses in its own tests but does not document. Compiled with and without it, the same flight must come
out bit for bit: that is what the batch's speed rests on, and what a numba upgrade could break."""

from __future__ import annotations

import types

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

    # The same source with numba's default flags (reference counting on), under a name of its own so that numba's
    # disk cache keeps it apart from advance_world (its index is per qualified name, not per flag): compiled once
    # per version of the sources and of numba (the cache folder and numba's index say which), not at every run.
    py = advance_world.py_func
    twin = types.FunctionType(py.__code__, py.__globals__, "advance_world_counted", py.__defaults__, py.__closure__)
    twin.__qualname__ = "advance_world_counted"
    counted = numba.njit(cache=True)(twin)
    assert advance_world.targetoptions.get("_nrt") is False
    a, b = _fly(advance_world, 200), _fly(counted, 200)
    assert a[-1, 10] > 0.1  # it flew: the take-off, wind and fault branches ran
    assert np.array_equal(a.view(np.int64), b.view(np.int64))


def test_a_block_of_vehicles_flies_each_lane_as_it_flies_alone():
    """quadrotor.physics.advance_block against advance_world, lane by lane and bit for bit: every lane its own
    plant, motors, wind and fault (ramped, intermittent, stuck, one total loss that crashes), two lanes idle, all
    starting on the ground; the vectorised RK4 and the motors computed once a period where they hold must change
    nothing."""
    from quadrotor.mismatch import Mismatch
    from quadrotor.physics import B_P, BLOCK, N_BLOCK_ROWS, S_CRASH, advance_block

    nominal = load_airframe("paper")
    timing = Timing()
    faults = [Fault(), Fault("hard-over", 1, 0.3, onset_s=0.05, ramp_s=0.1), Fault("intermittent", 2, 0.6, 0.02),
              Fault("stuck", 3, level=0.9, onset_s=0.1), Fault("total-loss", 1, onset_s=0.02),
              Fault("loss-of-effectiveness", 4, 0.5, onset_s=0.0)]
    lanes = []
    for b in range(BLOCK):
        af = Mismatch(mass_scale=0.9 + 0.02 * b).plant(nominal) if b % 3 else nominal
        world = World(seed=b, wind=Wind(speed=float(b % 4), direction_deg=20.0 * b,
                                        turbulence="moderate" if b % 2 else "none"),
                      motors=MotorDynamics(tau_s=0.02, rate_limit=40.0) if b % 4 == 1 else MotorDynamics())
        lanes.append((af, world, faults[b % len(faults)]))
    active = np.array([0.0 if b in (5, BLOCK - 1) else 1.0 for b in range(BLOCK)])
    crit = CrashCriteria().vector()
    fv = np.array([fault_vector((f,), w.seed) for _, w, f in lanes])
    wv = np.array([w.vector(timing.period_us, timing.substeps, af.w2_max) for af, w, _ in lanes])
    mix = np.array([mixer_matrix(af) for af, _, _ in lanes])
    w2max = np.array([af.w2_max for af, _, _ in lanes])
    blk = np.zeros(N_BLOCK_ROWS * BLOCK)
    for b, (af, _, _) in enumerate(lanes):
        blk[B_P * BLOCK + b::BLOCK][:len(model_params(af))] = model_params(af)
    xs, status = np.zeros((BLOCK, N_STATE)), np.zeros((BLOCK, 3))
    w2a, w2c, k = np.zeros((BLOCK, 4)), np.zeros((BLOCK, 4)), np.zeros((BLOCK, 6 * N_STATE))
    wst = np.array([new_world_state() for _ in range(BLOCK)])
    steady = np.zeros(BLOCK, dtype=np.bool_)
    alone = [(np.zeros(N_STATE), np.zeros(3), np.zeros(4), np.zeros(4), np.zeros((6, N_STATE)), new_world_state())
             for _ in range(BLOCK)]
    for n in range(150):
        t0 = float(n * timing.period_us)
        w2 = np.array([[1.4 + 0.01 * ((b + i) % 3) for i in range(4)] for b in range(BLOCK)]) * nominal.hover_w2
        advance_block(xs, active, w2, t0, float(timing.period_us), timing.substeps, mix, w2max, fv, crit, status,
                      w2a, w2c, k, wv, wst, blk, steady)
        for b in np.flatnonzero(active):
            af = lanes[b][0]
            x, st, a, c, kk, ws = alone[b]
            advance_world(x, w2[b], t0, float(timing.period_us), timing.substeps, model_params(af), mix[b],
                          af.w2_max, fv[b], crit, st, a, c, kk, wv[b], ws)
            got = np.concatenate([xs[b], status[b], w2a[b], w2c[b], wst[b]])
            want = np.concatenate([x, st, a, c, ws])
            assert np.array_equal(got.view(np.int64), want.view(np.int64)), (n, b)
    flying = [b for b in np.flatnonzero(active) if status[b, S_CRASH] == 0.0]
    assert status[4, S_CRASH] != 0.0  # the total loss crashed: the frozen-lane path ran
    assert all(xs[b, 10] > 0.1 for b in flying)  # the others took off: the ground and air paths ran
    assert not xs[5].any() and not xs[BLOCK - 1].any()  # idle lanes are left alone
