"""Transition (process) noise on the real tasks: ``s_{t+1} = f(s_t, a_t) + η_t``.

The noise perturbs the simulator's *physical state* after each step and the simulator continues
from the perturbed state; the observation, the reward and the goal are recomputed from it. It
is not observation noise. The state perturbed is, per task:

- ``"mountaincar"``: gymnasium's ``env.unwrapped.state = [x, ẋ]``; gymnasium's own clipping (the
  wall at x = −1.2 where a car moving left stops, |ẋ| ≤ 0.07, x ≤ 0.6) is applied again to the
  noisy state, so ``s' = clip(f(s, a) + η)``.
- ``"acrobot"``: our Acrobot's ``state = [θ1, θ2, θ̇1, θ̇2]``; the angles are wrapped to
  ``[-π, π]`` and the velocities capped at 4π and 9π again; cos/sin are recomputed from θ.
- ``"swingup"``: dm_control's ``physics.named.data.qpos = [slider x, hinge θ]`` and
  ``qvel = [ẋ, θ̇]``, followed by ``physics.forward()`` (cos/sin come from the pole's frame).

Each component gets ``η_i = scale · TYPICAL_STEP[task][i] · ε_i`` with ``ε_i`` i.i.d. from a
zero-mean, **unit-variance** member of the family (:func:`standard_sample`), so ``scale`` is the
noise's standard deviation in units of that component's typical one-step change.

Families (all zero mean, unit variance before scaling):

- ``gaussian``: ``N(0, 1)``;
- ``uniform``: ``U(-√3, √3)``;
- ``laplace``: Laplace with ``b = 1/√2``;
- ``student_t``: Student's t with ν = 3 degrees of freedom divided by ``√3`` (its std);
- ``mixture``: ``½ N(-2/√5, 1/5) + ½ N(2/√5, 1/5)``: two modes at ±0.894 with component std
  0.447 (separation 2 in units of the component spread ×2, as
  ``torchrl_oscar.theory.noise.make_noise("mixture", ·)``, rescaled to unit variance); bimodal.

``theory.noise`` (DPCBE's synthetic systems) has no Student t and parametrises its families by
spread rather than variance, so this module keeps its own five standardised families; they match
theory's ``gaussian``/``uniform``/``laplace`` up to the scale convention and theory's mixture up
to the factor √(5/4).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = [
    "NOISE_FAMILIES",
    "TYPICAL_STEP",
    "TYPICAL_STEP_NAMES",
    "NoiseConfig",
    "NoiseConfigError",
    "NoisyTransitions",
    "TransitionNoise",
    "make_noisy_cartpole",
    "measure_typical_step",
    "standard_distribution",
    "standard_sample",
]

NOISE_FAMILIES: tuple[str, ...] = ("none", "gaussian", "uniform", "laplace", "student_t", "mixture")

STUDENT_T_DOF = 3.0
_MIX_MEAN = 2.0 / math.sqrt(5.0)  # ±0.894
_MIX_STD = 1.0 / math.sqrt(5.0)  # 0.447: m² + σ² = 1, and m = 2σ > σ, so bimodal

#: the physical state each task's noise perturbs, in order
TYPICAL_STEP_NAMES: dict[str, tuple[str, ...]] = {
    "mountaincar": ("x", "x_dot"),
    "acrobot": ("theta1", "theta2", "theta1_dot", "theta2_dot"),
    "swingup": ("x", "theta", "x_dot", "theta_dot"),
}

#: Typical one-step change of each physical state component: the root mean square of
#: ``s_{t+1,i} - s_{t,i}`` (angles: the difference wrapped to ``[-π, π]``) over all transitions
#: of 10 full-length episodes (seeds 0–9) of the uniform random policy ``a ~ U[-1, 1]`` on the
#: noise-free simulator, measured by ``measure_typical_step(task, episodes=10, seed=0)``
#: (rounded to 3 significant digits). MountainCar: 9990 transitions (the random policy never
#: reaches the goal); Acrobot: 5000 transitions; Swing-up: 10000 transitions.
TYPICAL_STEP: dict[str, tuple[float, ...]] = {
    "mountaincar": (0.0135, 0.00139),
    "acrobot": (0.181, 0.308, 0.479, 0.815),
    "swingup": (0.00688, 0.0147, 0.0583, 0.0948),
}


def standard_sample(family: str, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """I.i.d. zero-mean, unit-variance draws of ``family`` (not ``"none"``), float64."""
    if family == "gaussian":
        return rng.standard_normal(shape)
    if family == "uniform":
        return rng.uniform(-math.sqrt(3.0), math.sqrt(3.0), shape)
    if family == "laplace":
        return rng.laplace(0.0, 1.0 / math.sqrt(2.0), shape)
    if family == "student_t":
        return rng.standard_t(STUDENT_T_DOF, shape) / math.sqrt(
            STUDENT_T_DOF / (STUDENT_T_DOF - 2.0)
        )
    if family == "mixture":
        sign = np.where(rng.random(shape) < 0.5, -1.0, 1.0)
        return sign * _MIX_MEAN + _MIX_STD * rng.standard_normal(shape)
    raise ValueError(f"unknown noise family {family!r}; allowed: {', '.join(NOISE_FAMILIES[1:])}")


def standard_distribution(family: str, scale: float = 1.0) -> Any:
    """The law of ``scale · ε`` as a scipy distribution (``cdf``, ``mean``, ``var``), for tests.

    The mixture, which scipy does not ship, is a small object with ``cdf``, ``mean`` and ``var``.
    """
    from scipy import stats

    if family == "gaussian":
        return stats.norm(scale=scale)
    if family == "uniform":
        half = math.sqrt(3.0) * scale
        return stats.uniform(loc=-half, scale=2.0 * half)
    if family == "laplace":
        return stats.laplace(scale=scale / math.sqrt(2.0))
    if family == "student_t":
        return stats.t(STUDENT_T_DOF, scale=scale / math.sqrt(STUDENT_T_DOF / (STUDENT_T_DOF - 2)))
    if family == "mixture":
        return _Mixture(scale)
    raise ValueError(f"unknown noise family {family!r}; allowed: {', '.join(NOISE_FAMILIES[1:])}")


class _Mixture:
    def __init__(self, scale: float) -> None:
        self.m, self.s = _MIX_MEAN * scale, _MIX_STD * scale

    def cdf(self, x):
        from scipy.special import ndtr

        x = np.asarray(x, dtype=np.float64)
        return 0.5 * (ndtr((x + self.m) / self.s) + ndtr((x - self.m) / self.s))

    def mean(self) -> float:
        return 0.0

    def var(self) -> float:
        return self.m**2 + self.s**2


class NoiseConfigError(ValueError):
    """A bad noise setting: the ``field`` (``family``, ``scale``, ``seed``), its ``value``
    and the ``rule`` it breaks (``validate`` reports it as ``env.noise.<field>``)."""

    def __init__(self, field: str, value: object, rule: str) -> None:
        super().__init__(f"noise {field}={value!r} is invalid: {rule}")
        self.field, self.value, self.rule = field, value, rule


@dataclass(frozen=True)
class NoiseConfig:
    """What ``env.noise`` says: a family, a scale (≥ 0) and a seed (``None``: the env's seed).

    Examples:
        >>> NoiseConfig.parse({"family": "laplace", "scale": 0.5, "seed": 3}).active
        True
        >>> NoiseConfig.parse(None).active
        False
    """

    family: str = "none"
    scale: float = 0.0
    seed: int | None = None

    def __post_init__(self) -> None:
        if self.family not in NOISE_FAMILIES:
            raise NoiseConfigError("family", self.family, f"allowed: {', '.join(NOISE_FAMILIES)}")
        scale = self.scale
        number = isinstance(scale, int | float) and not isinstance(scale, bool)
        if not (number and math.isfinite(scale) and scale >= 0):
            raise NoiseConfigError("scale", scale, "must be a finite number >= 0")
        if self.family == "none" and scale != 0:
            raise NoiseConfigError("scale", scale, "must be 0 with family=none (choose a family)")
        seed = self.seed
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise NoiseConfigError("seed", seed, "must be an integer or null")

    @property
    def active(self) -> bool:
        """Whether any noise is added (a family other than ``none`` and a scale above 0)."""
        return self.family != "none" and self.scale > 0

    @classmethod
    def parse(cls, value: NoiseConfig | Mapping | None) -> NoiseConfig:
        """From ``None`` (no noise), a :class:`NoiseConfig` or a mapping (``cfg.env.noise``)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            extra = set(value) - {"family", "scale", "seed"}
            if extra:
                raise ValueError(
                    f"unknown noise keys {sorted(extra)}; allowed: family, scale, seed"
                )
            return cls(**{k: value[k] for k in value})
        raise TypeError(f"noise must be None, a NoiseConfig or a mapping, got {value!r}")


class TransitionNoise:
    """Seeded per-step draws ``η = scale · typical_step · ε`` for one task.

    Args:
        family: one of :data:`NOISE_FAMILIES` other than ``"none"``.
        scale: std of ``η_i`` in units of ``typical_step[i]``.
        typical_step: per-component unit (default ``TYPICAL_STEP[task]``).
        seed: seed of the generator (``None``: fresh OS entropy).

    Attributes:
        last: the most recent draw (``None`` before the first), for tests and diagnostics.
    """

    def __init__(
        self,
        family: str,
        scale: float,
        typical_step: tuple[float, ...] | np.ndarray,
        seed: int | None = None,
    ) -> None:
        if family == "none" or family not in NOISE_FAMILIES:
            raise ValueError(
                f"TransitionNoise needs one of {', '.join(NOISE_FAMILIES[1:])}, got {family!r}"
            )
        self.family = family
        self.scale = float(scale)
        self.std = self.scale * np.asarray(typical_step, dtype=np.float64)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.last: np.ndarray | None = None

    def state_dict(self) -> dict:
        """The generator's state (a checkpoint component: resume draws the same noise)."""
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]

    @classmethod
    def for_task(cls, task: str, config: NoiseConfig, seed: int | None = None) -> TransitionNoise:
        """The noise of ``config`` on ``task``; ``config.seed`` wins over ``seed``."""
        return cls(
            config.family,
            config.scale,
            TYPICAL_STEP[task],
            seed=config.seed if config.seed is not None else seed,
        )

    def sample(self) -> np.ndarray:
        """One draw of ``η`` (one entry per physical state component)."""
        self.last = self.std * standard_sample(self.family, self.rng, self.std.shape)
        return self.last

    def __repr__(self) -> str:
        return f"TransitionNoise(family={self.family!r}, scale={self.scale}, seed={self.seed})"


def _wrap_angle(d: np.ndarray) -> np.ndarray:
    return (d + np.pi) % (2.0 * np.pi) - np.pi


def _perturb_mountaincar(sim: Any, eta: np.ndarray, action: np.ndarray) -> tuple:
    """Gymnasium's MountainCarContinuous: add ``η`` to ``[x, ẋ]``, clip as its ``step`` does,
    write the float32 state back; goal and reward ``100·goal − 0.1·a²`` on the noisy state."""
    position, velocity = np.asarray(sim.state, dtype=np.float64) + eta
    velocity = min(max(velocity, -sim.max_speed), sim.max_speed)
    position = min(max(position, sim.min_position), sim.max_position)
    if position == sim.min_position and velocity < 0:
        velocity = 0.0
    sim.state = np.array([position, velocity], dtype=np.float32)
    # float32 comparisons, as gymnasium's (numpy 2) and the Task's (torch) goal tests do
    terminated = bool(sim.state[0] >= sim.goal_position and sim.state[1] >= sim.goal_velocity)
    reward = (100.0 if terminated else 0.0) - math.pow(float(action[0]), 2) * 0.1
    return sim.state.copy(), reward, terminated


def _perturb_acrobot(sim: Any, eta: np.ndarray, action: np.ndarray) -> tuple:
    """Our Acrobot: add ``η`` to ``[θ1, θ2, θ̇1, θ̇2]``, then wrap the angles and cap the
    velocities as its ``step`` does; cos/sin, goal and reward (``0`` at the goal, else ``−1``)
    from it (:meth:`AcrobotContinuousEnv.settle`)."""
    return sim.settle(np.asarray(sim.state, dtype=np.float64) + eta)


_GYM_PERTURB = {"mountaincar": _perturb_mountaincar, "acrobot": _perturb_acrobot}


class NoisyTransitions(gym.Wrapper):
    """A gymnasium env whose every step ends at ``f(s, a) + η`` (MountainCar, our Acrobot).

    After the wrapped env's step, ``η`` is added to ``env.unwrapped.state``, the simulator's own
    clipping is applied again, and the observation, the reward and ``terminated`` are computed
    from the noisy state, which the next step starts from. ``truncated`` (the time limit) and
    ``info`` pass through.

    Args:
        env: ``gym.make("MountainCarContinuous-v0")`` or ``gym.make(ACROBOT_ENV_ID)``.
        task: ``"mountaincar"`` or ``"acrobot"``.
        noise: the draws (one component per physical state coordinate).
    """

    def __init__(self, env: gym.Env, task: str, noise: TransitionNoise) -> None:
        super().__init__(env)
        if task not in _GYM_PERTURB:
            raise ValueError(f"NoisyTransitions handles {tuple(_GYM_PERTURB)}, got {task!r}")
        self.task = task
        self.noise = noise
        self._perturb = _GYM_PERTURB[task]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        _, _, _, truncated, info = self.env.step(action)
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        obs, reward, terminated = self._perturb(self.env.unwrapped, self.noise.sample(), action)
        return obs, reward, terminated, truncated, info


def make_noisy_cartpole(noise: TransitionNoise, time_limit: float = float("inf")) -> Any:
    """dm_control ``cartpole/swingup`` whose every step ends at ``f(s, a) + η``.

    A ``dm_control.rl.control.Environment`` (so TorchRL's ``DMControlWrapper`` takes it) built
    from the suite's physics and task; its ``step`` adds ``η`` to ``qpos = [x, θ]`` and
    ``qvel = [ẋ, θ̇]``, calls ``physics.forward()`` and returns the observation and the reward
    of the noisy physics. The hinge angle is unbounded; cos/sin come from the pole's frame.
    """
    from dm_control import suite
    from dm_control.rl import control

    class _NoisyCartpole(control.Environment):
        def step(self, action: Any) -> Any:
            timestep = super().step(action)
            if timestep.first():  # the step was a reset (after a last step)
                return timestep
            eta = noise.sample()
            named = self.physics.named.data
            named.qpos["slider"] += eta[0]
            named.qpos["hinge_1"] += eta[1]
            named.qvel["slider"] += eta[2]
            named.qvel["hinge_1"] += eta[3]
            self.physics.forward()
            return timestep._replace(
                observation=self.task.get_observation(self.physics),
                reward=self.task.get_reward(self.physics),
            )

    base = suite.load("cartpole", "swingup", task_kwargs={"time_limit": time_limit})
    return _NoisyCartpole(
        base.physics, base.task, time_limit=time_limit, control_timestep=base.control_timestep()
    )


def measure_typical_step(task: str, episodes: int = 10, seed: int = 0) -> np.ndarray:
    """RMS one-step change of each physical state component under the uniform random policy.

    Runs ``episodes`` full-length episodes (reset seeds ``seed, seed + 1, …``; actions from
    ``numpy.random.default_rng(seed)``) on the noise-free simulator, stopping at the goal.
    Angles are differenced modulo 2π. This is how :data:`TYPICAL_STEP` was measured.
    """
    rng = np.random.default_rng(seed)
    angles = {"mountaincar": (), "acrobot": (0, 1), "swingup": (1,)}[task]
    deltas = []
    if task in ("mountaincar", "acrobot"):
        import gymnasium as gym

        from torchrl_oscar.envs.acrobot_continuous import ENV_ID

        env_id = "MountainCarContinuous-v0" if task == "mountaincar" else ENV_ID
        env = gym.make(env_id)
        for ep in range(episodes):
            env.reset(seed=seed + ep)
            done = False
            while not done:
                before = np.array(env.unwrapped.state, dtype=np.float64)
                _, _, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, size=(1,)))
                deltas.append(np.array(env.unwrapped.state, dtype=np.float64) - before)
                done = term or trunc
    elif task == "swingup":
        with warnings.catch_warnings():  # dm_control's GLFW probe without a display (real.py)
            warnings.filterwarnings("ignore", message=r".*DISPLAY environment variable is missing")
            from dm_control import suite

        env = suite.load("cartpole", "swingup", task_kwargs={"random": seed})
        for _ in range(episodes):
            ts = env.reset()
            physics = env.physics
            while not ts.last():
                before = np.concatenate([physics.data.qpos, physics.data.qvel])
                ts = env.step(rng.uniform(-1.0, 1.0, size=(1,)))
                deltas.append(np.concatenate([physics.data.qpos, physics.data.qvel]) - before)
    else:
        raise ValueError(f"unknown task {task!r}; expected one of {tuple(TYPICAL_STEP_NAMES)}")
    d = np.asarray(deltas)
    for i in angles:
        d[:, i] = _wrap_angle(d[:, i])
    return np.sqrt((d**2).mean(axis=0))
