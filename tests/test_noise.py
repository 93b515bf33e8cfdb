"""Transition noise on the real tasks (``env.noise``) and the exact-W* study of MountainCar.

The env tests check that the noise is *transition* noise: the simulator's state is perturbed and
the next step starts from it (compared against the noise-free simulator set by hand), that the
goal and the reward come from the noisy state, that each family has the configured law, that a
seed fixes the noise, and that ``none`` is today's env bit for bit. The W* tests check that the
library reproduces MountainCar's unclipped transitions exactly and that Theorem 3.2's ball covers
W* at rate ≥ 1 − δ under every family (``scripts/noise_wstar.py``).
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDictBase
from training_utils import load_script

from torchrl_oscar.envs import ACROBOT_ENV_ID, ENV_NAMES, make_env
from torchrl_oscar.envs.noise import (
    NOISE_FAMILIES,
    TYPICAL_STEP,
    TYPICAL_STEP_NAMES,
    NoiseConfig,
    NoisyTransitions,
    TransitionNoise,
    make_noisy_cartpole,
    measure_typical_step,
    standard_distribution,
    standard_sample,
)
from torchrl_oscar.tasks import get_task
from torchrl_oscar.training.config import ConfigError, compose, validate

FAMILIES = NOISE_FAMILIES[1:]


def _replay(name: str, actions: torch.Tensor, noise=None, seed: int = 3) -> TensorDictBase:
    """Roll ``actions`` through a fresh env (40-step episodes, resets included)."""
    env = make_env(name, seed=seed, max_steps=40, noise=noise)
    it = iter(actions)

    def policy(td: TensorDictBase) -> TensorDictBase:
        td["action"] = next(it)
        return td

    return env.rollout(len(actions), policy=policy, break_when_any_done=False)


ACTIONS = torch.rand(100, 1, generator=torch.Generator().manual_seed(1)) * 2 - 1


# ----------------------------------------------------------------------------- the families
@pytest.mark.parametrize("family", FAMILIES)
def test_family_law_at_the_configured_scale(family: str) -> None:
    """Mean 0, variance scale², and the scipy law (KS) of ``scale · TYPICAL_STEP · ε``."""
    scale, n = 0.5, 200_000
    noise = TransitionNoise.for_task("mountaincar", NoiseConfig(family, scale, seed=11))
    np.testing.assert_allclose(noise.std, scale * np.asarray(TYPICAL_STEP["mountaincar"]))
    eps = standard_sample(family, np.random.default_rng(5), (n,))
    x = scale * eps
    assert abs(x.mean()) < 5 * scale / math.sqrt(n)
    tol = 0.1 if family == "student_t" else 0.02  # t(3) has no fourth moment
    assert x.var() == pytest.approx(scale**2, rel=tol)
    law = standard_distribution(family, scale)
    assert law.mean() == pytest.approx(0.0, abs=1e-12)
    assert law.var() == pytest.approx(scale**2, rel=1e-12)
    assert stats.kstest(x, law.cdf).pvalue > 1e-3
    # the draws the env uses: per component, std = scale × typical one-step change
    draws = np.array([noise.sample() for _ in range(4000)])
    for i, unit in enumerate(TYPICAL_STEP["mountaincar"]):
        assert (
            stats.kstest(draws[:, i], standard_distribution(family, scale * unit).cdf).pvalue > 1e-3
        )


def test_the_ks_test_tells_the_families_apart() -> None:
    x = standard_sample("laplace", np.random.default_rng(0), (20_000,))
    assert stats.kstest(x, standard_distribution("gaussian").cdf).pvalue < 1e-6
    m = standard_sample("mixture", np.random.default_rng(0), (200_000,))
    hist, edges = np.histogram(m, bins=41, range=(-2, 2))
    centre, mode = hist[20], hist[np.searchsorted(edges, 0.894) - 1]
    assert centre < 0.6 * mode  # bimodal: a dip at 0 between the modes ±0.894


def test_same_seed_same_noise() -> None:
    a = TransitionNoise("laplace", 0.5, TYPICAL_STEP["acrobot"], seed=4)
    b = TransitionNoise("laplace", 0.5, TYPICAL_STEP["acrobot"], seed=4)
    c = TransitionNoise("laplace", 0.5, TYPICAL_STEP["acrobot"], seed=5)
    ra, rb, rc = ([n.sample() for _ in range(10)] for n in (a, b, c))
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(ra, rc)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_same_seed_same_noisy_trajectory(name: str) -> None:
    noise = {"family": "student_t", "scale": 0.5, "seed": 7}
    a, b = _replay(name, ACTIONS, noise), _replay(name, ACTIONS, noise)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    c = _replay(name, ACTIONS, {**noise, "seed": 8})
    assert not torch.equal(a["next", "observation"], c["next", "observation"])
    clean = _replay(name, ACTIONS)
    torch.testing.assert_close(a["observation"][0], clean["observation"][0], rtol=0, atol=0)
    assert not torch.equal(a["next", "observation"], clean["next", "observation"])


@pytest.mark.parametrize("name", ENV_NAMES)
def test_none_is_todays_env_bit_for_bit(name: str) -> None:
    today = _replay(name, ACTIONS)
    for noise in (NoiseConfig(), {"family": "none", "scale": 0.0, "seed": 3}):
        env = make_env(name, seed=3, max_steps=40, noise=noise)
        assert env.transition_noise is None
        torch.testing.assert_close(_replay(name, ACTIONS, noise), today, rtol=0, atol=0)
    # a family at scale 0 adds nothing either
    torch.testing.assert_close(
        _replay(name, ACTIONS, {"family": "gaussian", "scale": 0.0}), today, rtol=0, atol=0
    )


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"family": "cauchy", "scale": 1.0}, "cauchy"),
        ({"family": "gaussian", "scale": -0.1}, "scale"),
        ({"family": "gaussian", "scale": float("inf")}, "scale"),
        ({"family": "none", "scale": 0.5}, "scale"),
        ({"family": "gaussian", "scale": 0.1, "sigma": 2}, "sigma"),
    ],
)
def test_bad_noise_in_make_env(bad: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_env("mountaincar", seed=0, noise=bad)


# --------------------------------------------------------------- transition, not observation
def _mountaincar_pair(eta_seed: int):
    noise = TransitionNoise("gaussian", 1.0, TYPICAL_STEP["mountaincar"], seed=eta_seed)
    noisy = NoisyTransitions(gym.make("MountainCarContinuous-v0"), "mountaincar", noise)
    free = gym.make("MountainCarContinuous-v0")
    noisy.reset(seed=0)
    free.reset(seed=0)
    return noisy, free, noise


def test_mountaincar_next_step_starts_from_the_perturbed_state() -> None:
    noisy, free, noise = _mountaincar_pair(1)
    s0 = np.array([-0.5, 0.01], dtype=np.float32)
    for env in (noisy, free):
        env.unwrapped.state = s0.copy()
    a = np.array([0.7], dtype=np.float32)
    obs1, *_ = noisy.step(a)
    clean1, *_ = free.step(a)
    eta1 = noise.last
    np.testing.assert_allclose(obs1, clean1 + eta1, rtol=0, atol=1e-7)  # float32 state
    np.testing.assert_array_equal(obs1, noisy.unwrapped.state)
    assert np.abs(eta1).min() > 1e-6  # really perturbed
    # one step from the perturbed state = the noise-free step from it, plus the new draw
    free.unwrapped.state = noisy.unwrapped.state.copy()
    obs2, *_ = noisy.step(a)
    clean2, *_ = free.step(a)
    np.testing.assert_allclose(obs2 - noise.last, clean2, rtol=0, atol=1e-7)
    # and not the noise-free step from the noise-free state
    free.unwrapped.state = clean1.copy()
    clean2_from_clean, *_ = free.step(a)
    assert np.abs(obs2 - noise.last - clean2_from_clean).max() > 1e-5


def test_mountaincar_noisy_state_is_clipped_like_the_simulator() -> None:
    noise = TransitionNoise("uniform", 40.0, TYPICAL_STEP["mountaincar"], seed=0)  # huge
    env = NoisyTransitions(gym.make("MountainCarContinuous-v0"), "mountaincar", noise)
    env.reset(seed=0)
    for _ in range(300):
        obs, _, terminated, *_ = env.step(np.array([-1.0], dtype=np.float32))
        assert -1.2 <= obs[0] <= 0.6 and abs(obs[1]) <= 0.07
        if obs[0] == -1.2:
            assert obs[1] >= 0  # the wall stops a car moving left
        if terminated:
            break


def test_acrobot_next_step_starts_from_the_perturbed_state_and_angles_stay_angles() -> None:
    noise = TransitionNoise("laplace", 1.0, TYPICAL_STEP["acrobot"], seed=2)
    noisy = NoisyTransitions(gym.make(ACROBOT_ENV_ID), "acrobot", noise)
    free = gym.make(ACROBOT_ENV_ID)
    noisy.reset(seed=0)
    free.reset(seed=0)
    s0 = np.array([3.1, -0.2, 1.0, -2.0])  # θ1 near π: the noise may wrap it
    for env in (noisy, free):
        env.unwrapped.state = s0.copy()
    a = np.array([0.3], dtype=np.float32)
    obs1, *_ = noisy.step(a)
    free.step(a)
    state1 = noisy.unwrapped.state
    expected = free.unwrapped.state + noise.last
    expected[:2] = (expected[:2] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(state1, expected, rtol=0, atol=1e-12)
    assert np.all(np.abs(state1[:2]) <= np.pi)
    th1, th2 = state1[:2]
    np.testing.assert_allclose(
        obs1, [np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2), *state1[2:]], atol=1e-7
    )
    free.unwrapped.state = state1.copy()
    noisy.step(a)
    free.step(a)
    expected = free.unwrapped.state + noise.last
    expected[:2] = (expected[:2] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(noisy.unwrapped.state, expected, rtol=0, atol=1e-12)


def test_swingup_next_step_starts_from_the_perturbed_physics() -> None:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*DISPLAY environment variable is missing")
        from dm_control import suite
    noise = TransitionNoise("mixture", 1.0, TYPICAL_STEP["swingup"], seed=3)
    noisy = make_noisy_cartpole(noise)
    free = suite.load("cartpole", "swingup", task_kwargs={"time_limit": float("inf")})

    def state(env) -> np.ndarray:
        return np.concatenate([env.physics.data.qpos, env.physics.data.qvel])

    def set_state(env, s) -> None:  # keeps data.ctrl (the reward's control term reads it)
        env.physics.data.qpos[:] = s[:2]
        env.physics.data.qvel[:] = s[2:]
        env.physics.forward()

    noisy.reset()
    free.reset()
    s0 = np.array([0.1, 2.5, -0.3, 1.2])
    set_state(noisy, s0)
    set_state(free, s0)
    a = np.array([0.4])
    ts = noisy.step(a)
    free.step(a)
    s1 = state(noisy)
    np.testing.assert_allclose(s1, state(free) + noise.last, rtol=0, atol=1e-12)
    # observation and reward from the noisy physics
    np.testing.assert_allclose(ts.observation["position"], [s1[0], np.cos(s1[1]), np.sin(s1[1])])
    np.testing.assert_allclose(ts.observation["velocity"], s1[2:])
    set_state(free, s1)
    assert ts.reward == pytest.approx(free.task.get_reward(free.physics), abs=1e-12)
    noisy.step(a)
    free.step(a)
    np.testing.assert_allclose(state(noisy), state(free) + noise.last, rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", ["mountaincar", "acrobot"])
def test_goal_and_reward_come_from_the_noisy_state(name: str) -> None:
    """Through TorchRL: ``terminated`` and the reward equal the Task's on the noisy next obs."""
    task = get_task(name)
    scale = 3.0 if name == "mountaincar" else 2.0  # noise large enough to reach the goal
    env = make_env(name, seed=0, max_steps=999, noise={"family": "laplace", "scale": scale})
    torch.manual_seed(0)
    hits = 0
    for _ in range(3):
        td = env.rollout(999, break_when_any_done=True)
        nxt = td["next", "observation"]
        np.testing.assert_array_equal(td["next", "terminated"], task.terminated(nxt))
        expected = task.reward(td["observation"], td["action"], nxt)
        torch.testing.assert_close(td["next", "reward"], expected, rtol=0, atol=1e-6)
        hits += int(td["next", "terminated"].any())
        torch.testing.assert_close(td["observation"][1:], nxt[:-1], rtol=0, atol=0)
    assert hits > 0  # some episode really ended at a (noisy) goal


def test_torchrl_env_observes_the_perturbed_state() -> None:
    env = make_env("acrobot", seed=0, max_steps=10, noise={"family": "gaussian", "scale": 1.0})
    td = env.reset()
    sim = env.base_env._env.unwrapped
    td["action"] = torch.tensor([0.5])
    out = env.step(td)["next", "observation"].numpy()
    th1, th2, w1, w2 = sim.state
    np.testing.assert_allclose(
        out, [np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2), w1, w2], atol=1e-6
    )
    assert env.transition_noise.last is not None


# ------------------------------------------------------------------------ typical step
@pytest.mark.parametrize("name", ENV_NAMES)
def test_typical_step_constants_are_the_recorded_measurement(name: str) -> None:
    """``TYPICAL_STEP`` is ``measure_typical_step(task, 10, 0)`` to 3 significant digits."""
    assert len(TYPICAL_STEP[name]) == len(TYPICAL_STEP_NAMES[name])
    measured = measure_typical_step(name, episodes=10, seed=0)
    assert [float(f"{v:.3g}") for v in measured] == list(TYPICAL_STEP[name])


# ------------------------------------------------------------------------------ config
@pytest.mark.parametrize(
    "overrides, pattern",
    [
        (["env.noise.family=cauchy"], r"env.noise.family='cauchy' is invalid: allowed: none"),
        (
            ["env.noise.family=gaussian", "env.noise.scale=-0.5"],
            r"env.noise.scale=-0.5 is invalid: must be a finite number >= 0",
        ),
        (["env.noise.family=gaussian", "env.noise.scale=nan"], r"env.noise.scale=nan is invalid"),
        (["env.noise.scale=0.5"], r"env.noise.scale=0.5 is invalid: must be 0 with"),
        (["env.noise.family=laplace", "env.noise.seed=abc"], r"env.noise.seed='abc' is invalid"),
    ],
)
def test_validate_rejects_bad_noise(overrides: list[str], pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        validate(compose(overrides))


@pytest.mark.parametrize("env", ENV_NAMES)
def test_noise_config_defaults(env: str) -> None:
    cfg = compose([f"env={env}", "seed=5"])
    assert dict(cfg.env.noise) == {"family": "none", "scale": 0.0, "seed": 5}
    validate(cfg)
    validate(compose([f"env={env}", "env.noise.family=laplace", "env.noise.scale=0.5"]))


def test_make_components_passes_the_noise() -> None:
    from torchrl_oscar.training.factories import make_components

    overrides = ["env=acrobot", "algo=sac", "seed=2", "env.noise.family=laplace"]
    cfg = compose([*overrides, "env.noise.scale=0.5"])
    validate(cfg)
    c = make_components(cfg, get_task("acrobot"))
    for env, seed in ((c.env, 2), (c.eval_env, 10_002)):
        noise = env.transition_noise
        assert (noise.family, noise.scale, noise.seed) == ("laplace", 0.5, seed)
    c = make_components(compose(["env=acrobot", "algo=sac"]), get_task("acrobot"))
    assert c.env.transition_noise is None and c.eval_env.transition_noise is None


# ------------------------------------------------------------------- part 2: exact W*
def test_library_reproduces_w_star_on_unclipped_noise_free_transitions() -> None:
    ex = load_script("noise_wstar")
    data = ex.collect("none", 0.0, 3, seed=0)
    assert data.exact.mean() > 0.99
    phi = ex.features(data.s, data.a)
    residual = data.s_next - phi @ ex.w_star().T
    assert np.abs(residual[data.exact]).max() < 1e-6  # float32 state rounding only
    assert (ex.w_star() != 0).sum() == 7


def test_clipped_transitions_are_excluded() -> None:
    """With the car driven into the wall, W* fails exactly on the transitions marked clipped."""
    ex = load_script("noise_wstar")
    env = gym.make("MountainCarContinuous-v0")
    env.reset(seed=0)
    rows = []
    for t in range(400):
        s = np.array(env.unwrapped.state, dtype=np.float64)
        a = np.array([1.0 if (t // 60) % 2 else -1.0], dtype=np.float32)  # pump
        env.step(a)
        rows.append((*s, a[0], *np.asarray(env.unwrapped.state, np.float64)))
    arr = np.asarray(rows)
    s, a, s_next = arr[:, :2], arr[:, 2:3], arr[:, 3:5]
    exact = ex.unclipped(s, a, s_next)
    residual = np.abs(s_next - ex.features(s, a) @ ex.w_star().T).max(1)
    assert (~exact).sum() > 0
    assert residual[exact].max() < 1e-6
    assert residual[~exact].min() > 1e-6


@pytest.mark.parametrize("family", FAMILIES)
def test_theorem_3_2_ball_covers_w_star_under_each_family(family: str) -> None:
    """The ball at σ²β(δ, ρ/σ²) + α‖W*‖² (δ = 0.1) holds W* in ≥ 1 − δ of the draws (3-sd
    binomial floor), and it is not vacuous: W* moved by 0.05 on the constant column is out."""
    ex = load_script("noise_wstar")
    reps, delta = 30, ex.DELTA
    covered = excluded = 0
    moved = ex.w_star()
    moved[0, 0] += 0.05
    for rep in range(reps):
        data = ex.collect(family, 1.0, 1, seed=rep).first(1)
        m, radius, ball = ex.theorem_ball(data, family, 1.0)
        covered += bool((m <= radius).all())
        excluded += bool(ball.mahalanobis_sq(torch.from_numpy(moved))[0] > radius[0])
    floor = 1 - delta - 3 * math.sqrt(delta * (1 - delta) / reps)
    assert covered / reps >= floor, covered
    assert excluded / reps >= 0.95, excluded


def test_strong_noise_alone_swings_the_acrobot_up_and_weak_noise_does_not() -> None:
    """Why the Acrobot noise runs use scale 0.1 (``scripts/noise_policies.py``): at 0.5 the
    zero-torque policy reaches the goal, at 0.1 (and without noise) it stays at -500."""
    returns = load_script("noise_policies").episode_returns
    for family, scale in (("none", 0.0), ("gaussian", 0.1), ("student_t", 0.1)):
        r, goal = returns("acrobot", family, scale, "zero", 2)
        assert list(r) == [-500.0, -500.0] and not goal.any(), family
    r, goal = returns("acrobot", "gaussian", 0.5, "zero", 2)
    assert goal.all() and (r > -500).all()
