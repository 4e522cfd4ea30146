"""The Gymnasium environments: Gymnasium's checks, next-step autoreset, seeding, randomisation, the reward's terms,
and an episode flown by a policy against that policy's simulate flight, bit for bit."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector.utils import batch_space

import quadftc.learn  # noqa: F401 (registers the environments)
from quadftc.lab.simulate import fly
from quadftc.learn.envs import QuadEnv, QuadVectorEnv
from quadftc.learn.export import pd_policy
from quadlaws.law_kernels import O_W2
from quadlaws.policy import save_policy
from quadrotor.fault import F_GAMMA, F_MOTOR

SHORT = {"duration": 2.0}  # 500 control periods


@pytest.mark.parametrize("env_id", ["quadftc/Hover-v0", "quadftc/SquareFault-v0"])
def test_the_single_environment_passes_gymnasiums_checker(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # positions and velocities are unbounded
        check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.observation_space.shape == (38,)
    assert len(env.unwrapped.metadata["observation_fields"]) == 38


def test_the_vector_environment_is_gymnasiums_native_kind_with_batched_spaces():
    venv = gym.make_vec("quadftc/SquareFault-v0", num_envs=5, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, QuadVectorEnv) and isinstance(venv.unwrapped, gym.vector.VectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert venv.observation_space == batch_space(venv.single_observation_space, 5)
    assert venv.action_space == batch_space(venv.single_action_space, 5)
    obs, info = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    for _ in range(20):
        obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
        assert venv.observation_space.contains(obs)
        assert rew.shape == term.shape == trunc.shape == (5,) and term.dtype == trunc.dtype == np.bool_
        assert set(info) >= {"fault_gamma", "_fault_gamma", "reward_tracking"}
    # the arrays returned are the caller's: a later step does not change them (Gymnasium's data-reuse check)
    kept = obs.copy()
    venv.step(venv.action_space.sample())
    assert np.array_equal(kept, obs)


def test_an_ended_episode_resets_on_the_next_step_ignoring_its_action():
    venv = QuadVectorEnv(3, scenario=SHORT)
    first, _ = venv.reset(seed=0)
    assert np.array_equal(first[0], first[1])  # no randomisation: every vehicle starts alike
    hover = np.zeros((3, 4))
    hover[2] = [0.5, 1.0, 0.0, 0.0]  # 1.5 mg, full roll torque: vehicle 2 lifts, rolls over and falls
    ended_at = {}
    for k in range(1, 501):
        obs, rew, term, trunc, _ = venv.step(hover)
        for i in np.flatnonzero(term | trunc):
            ended_at.setdefault(int(i), (k, bool(term[i])))
        if 2 in ended_at and k == ended_at[2][0]:
            break
    k2, crashed = ended_at[2]
    assert crashed and k2 < 500
    # the next step resets vehicle 2 whatever it is told: first observation, reward 0, neither flag
    obs, rew, term, trunc, _ = venv.step(np.full((3, 4), 0.7))
    assert np.array_equal(obs[2], first[2]) and rew[2] == 0.0 and not term[2] and not trunc[2]
    assert venv.fleet.steps[2] == 0 and venv.fleet.steps[0] == k2 + 1
    # the others fly on to the mission's end: truncated at its 500th period, reset at the 501st
    for _ in range(k2 + 2, 501):
        obs, rew, term, trunc, _ = venv.step(hover * 0)
    assert trunc[0] and trunc[1] and not term[0]
    obs, rew, term, trunc, _ = venv.step(hover)
    assert np.array_equal(obs[0], first[0]) and rew[0] == 0.0


def test_same_step_autoreset_returns_the_next_episodes_first_observation_at_once():
    venv = QuadVectorEnv(2, autoreset_mode="SameStep", scenario={"duration": 0.1})
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    first, _ = venv.reset(seed=0)
    for _ in range(24):
        obs, rew, term, trunc, info = venv.step(np.zeros((2, 4)))
        assert not (term | trunc).any() and "final_obs" not in info
    last_state = venv.fleet.x.copy()
    obs, rew, term, trunc, info = venv.step(np.zeros((2, 4)))  # the 25th period: the mission's end
    assert trunc.all() and info["_final_obs"].all()
    assert np.array_equal(obs, first) and venv.fleet.steps.tolist() == [0, 0]
    assert not np.array_equal(info["final_obs"][0], first[0]) and rew[0] != 0.0
    assert not np.array_equal(last_state, venv.fleet.x) or np.array_equal(last_state, 0 * last_state)
    obs, rew, term, trunc, info = venv.step(np.zeros((2, 4)))  # the new episode's first period: flown, not reset
    assert venv.fleet.steps.tolist() == [1, 1]


def _episode(venv: QuadVectorEnv, seed: int, n: int) -> list[tuple]:
    rng = np.random.default_rng(99)
    out = [venv.reset(seed=seed)]
    for _ in range(n):
        out.append(venv.step(rng.uniform(-1.0, 1.0, (venv.num_envs, 4))))
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b)


def test_the_same_seed_gives_the_same_episodes():
    kw = {"scenario": {"duration": 0.2, "fault_time": 0.0}, "randomise": {"gamma": {"uniform": [0.0, 0.6]},
                                                                          "motor": [1, 2, 3, 4], "seeds": 1,
                                                                          "turbulence": ["none", "light"]}}
    a = _episode(QuadVectorEnv(4, **kw), 7, 120)
    b = _episode(QuadVectorEnv(4, **kw), 7, 120)
    c = _episode(QuadVectorEnv(4, **kw), 8, 120)
    assert all(_same(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0][1]["fault_gamma"], c[0][1]["fault_gamma"])
    single = [QuadEnv(**kw) for _ in range(2)]
    runs = []
    for env in single:
        obs, _info = env.reset(seed=5)
        run = [obs]
        for _ in range(40):
            run.append(env.step(np.array([0.2, 0.1, -0.1, 0.0]))[0])
        runs.append(np.array(run))
    assert np.array_equal(runs[0], runs[1])


def test_each_episode_draws_its_fault_and_info_carries_the_ground_truth():
    venv = QuadVectorEnv(16, scenario={"duration": 0.2, "fault_time": 0.1},
                         randomise={"gamma": {"uniform": [0.0, 0.6]}, "motor": [1, 2, 3, 4]})
    info = venv.reset(seed=1)[1]
    g = info["fault_gamma"]
    assert np.all((g >= 0.0) & (g <= 0.6)) and len(set(g.tolist())) == 16
    assert set(info["fault_motor"].tolist()) <= {1, 2, 3, 4} and len(set(info["fault_motor"].tolist())) > 1
    # the truth is what the plant flies: the kernel's fault rows
    assert np.array_equal(venv.fleet.faults[:, F_GAMMA], g)
    assert np.array_equal(venv.fleet.faults[:, F_MOTOR] + 1, info["fault_motor"])
    assert not info["fault_active"].any()
    zero = np.zeros((16, 4))
    for _ in range(25):  # 0.1 s: the onset
        info = venv.step(zero)[4]
    assert info["fault_active"].all()
    for _ in range(25):
        _obs, _, _, trunc, info = venv.step(zero)
    assert trunc.all()
    info = venv.step(zero)[4]  # every vehicle starts a new episode with a new draw
    assert not np.array_equal(info["fault_gamma"], g) and not info["fault_active"].any()


def test_randomising_what_the_vehicles_share_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"randomise\.reference"):
        QuadVectorEnv(2, randomise={"reference": ["ramp", "step"]})
    with pytest.raises(ValueError, match=r"axes\.gama"):
        QuadVectorEnv(2, randomise={"gama": [0.1]})


def test_the_rewards_terms_are_the_documented_formulas_and_weights():
    weights = {"tracking": 2.0, "survival": 0.5, "effort": 3.0, "smoothness": 7.0, "crash": 11.0}
    env = QuadEnv(scenario={"duration": 2.0}, reward=weights)
    env.reset(seed=0)
    f = env.fleet
    a = np.array([0.3, -0.2, 0.1, 0.5])
    _, r, _, _, info = env.step(a)
    ref = f.out[0, 12:15]  # the reference at the next period, which the observation holds too
    e = np.linalg.norm(f.x[0, [6, 8, 10]] - ref)
    w2 = f.out[0, O_W2:O_W2 + 4] / f.airframe.w2_max
    terms = {"tracking": -e, "survival": 1.0, "effort": -np.mean(w2 ** 2), "smoothness": -np.mean(a ** 2),
             "crash": 0.0}
    for k, v in terms.items():
        assert info[f"reward_{k}"] == pytest.approx(v, rel=1e-12, abs=1e-15), k
    assert r == pytest.approx(sum(weights[k] * v for k, v in terms.items()), rel=1e-12)
    b = np.array([0.3, -0.2, 0.1, -0.5])
    _, r, _, _, info = env.step(b)
    assert info["reward_smoothness"] == pytest.approx(-np.mean((b - a) ** 2), rel=1e-12)


def test_a_policys_episode_is_its_laws_simulate_flight_bit_for_bit(tmp_path):
    """The environment and the law share the observation and the action's meaning (quadlaws.policy): the PD
    cascade as one linear layer flies the square with a biting fault the same in both, to the last bit."""
    env = QuadEnv(scenario={"duration": 15.0, "gamma": 0.3, "reference": "step"})
    policy = pd_policy(env)
    path = save_policy(tmp_path / "pd.npz", policy)
    obs, _ = env.reset(seed=0)
    states = []
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs))
        states.append(env.fleet.x[0].copy())
        if term or trunc:
            break
    assert trunc and info["verdict"]["completed"]
    assert info["verdict"]["max_position_error_m"] > 1.0  # the step reference: a real manoeuvre, not a hover
    flight = fly(env.fleet.base.with_controller(str(path)))
    assert np.array_equal(flight.acc, env.fleet.acc[0])
    recorded = flight.data.table()[:, 1:13]
    assert np.array_equal(recorded[1:], np.array(states))  # the record: t = 0 and the end of every period


def test_the_vector_environment_flies_each_vehicle_as_the_single_one_does():
    kw = {"scenario": {"duration": 1.0, "gamma": 0.3, "fault_time": 0.2}, "action": "u-unfiltered"}
    venv = QuadVectorEnv(3, **kw)
    env = QuadEnv(**kw)
    rng = np.random.default_rng(4)
    acts = rng.uniform(-0.3, 0.3, (60, 3, 4))
    vo, _ = venv.reset(seed=0)
    for i in range(3):
        o, _ = env.reset(seed=0)
        assert np.array_equal(o, vo[i])
    vobs = [venv.step(a)[0] for a in acts]
    for i in range(3):
        env.reset(seed=0)
        for k in range(60):
            o = env.step(acts[k, i])[0]
            assert np.array_equal(o, vobs[k][i]), (i, k)
