"""The real environments as TorchRL envs: :func:`make_env` (the paper's three tasks) and the
generic :func:`make_gym_env` / :func:`make_dm_control_env` that a config's ``env.make`` names
for any other gymnasium or dm_control system (``conf/env/pendulum.yaml``, ``docs/own_system.md``).

Every env returned here has float32 specs, one ``"observation"`` entry laid out as the matching
:class:`~torchrl_oscar.tasks.Task` expects, an ``"action"`` entry, a ``"step_count"`` entry and
an episode limit enforced by :class:`~torchrl.envs.StepCounter` (``truncated``); the task's own
termination (the goal) sets ``terminated``.

- ``"mountaincar"``: gymnasium ``MountainCarContinuous-v0``; observation ``[x, ẋ]``; 999 steps.
- ``"acrobot"``: gymnasium ``torchrl_oscar/AcrobotContinuous-v0``; observation
  ``[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]``; 500 steps.
- ``"swingup"``: dm_control ``cartpole/swingup``; observation ``[x, cos θ, sin θ, ẋ, θ̇]``
  (dm_control's ``position`` then ``velocity``, cast to float32); 1000 steps. No GL needed.

An env factory for ``env.make`` is any callable ``make(seed, *, max_steps, device[, noise])``
returning such an env (``noise`` is passed only when the env config has an ``env.noise`` entry).

``noise=`` adds transition noise ``s' = f(s, a) + η`` to the simulator's physical state (see
:mod:`torchrl_oscar.envs.noise`); without it (or with family ``"none"``) the env is built exactly
as before, bit for bit.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import gymnasium as gym
import torch
from torchrl.envs import (
    CatTensors,
    Compose,
    DMControlEnv,
    DMControlWrapper,
    DoubleToFloat,
    EnvBase,
    GymEnv,
    GymWrapper,
    StepCounter,
    TransformedEnv,
)

from torchrl_oscar.envs.acrobot_continuous import ENV_ID as ACROBOT_ENV_ID
from torchrl_oscar.envs.noise import (
    NoiseConfig,
    NoisyTransitions,
    TransitionNoise,
    make_noisy_cartpole,
)
from torchrl_oscar.tasks import TASK_NAMES, get_task

__all__ = ["ENV_NAMES", "make_dm_control_env", "make_env", "make_gym_env"]

ENV_NAMES: tuple[str, ...] = TASK_NAMES


def _check_max_steps(max_steps: int | None, default: int) -> int:
    if max_steps is None:
        return default
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"`max_steps` must be a positive int or None, got {max_steps!r}.")
    return max_steps


def make_env(
    name: str,
    seed: int | None = None,
    *,
    max_steps: int | None = None,
    device: torch.device | str = "cpu",
    noise: NoiseConfig | Mapping | None = None,
) -> TransformedEnv:
    """Build the real environment of task ``name`` as a TorchRL env.

    Args:
        name: one of :data:`ENV_NAMES` (``"mountaincar"``, ``"acrobot"``, ``"swingup"``).
        seed: seed of the env's random generator (initial states); ``None`` leaves it unseeded.
            Same seed and same actions give the same trajectory.
        max_steps: episode length cap (default: the paper's, ``get_task(name)
            .max_episode_steps``); also exposed as ``env.max_steps``.
        device: device of the returned tensors.
        noise: transition noise: ``None`` (none), a :class:`~torchrl_oscar.envs.noise.
            NoiseConfig` or a mapping with ``family``, ``scale`` and ``seed`` (``cfg.env.noise``).
            Its ``seed`` seeds the noise generator (``None``: this ``seed``); the generator is
            exposed as ``env.transition_noise`` (``None`` without noise).

    Returns:
        A :class:`~torchrl.envs.TransformedEnv` with keys ``"observation"`` (float32),
        ``"action"`` (float32, in ``[-1, 1]``), ``"reward"`` (float32), ``"done"``,
        ``"terminated"``, ``"truncated"`` and ``"step_count"``.

    Raises:
        ValueError: for an unknown ``name``, a bad ``max_steps`` or a bad ``noise``.

    Examples:
        >>> env = make_env("mountaincar", seed=0, max_steps=10)
        >>> env.rollout(100).shape, env.max_steps
        (torch.Size([10]), 10)
    """
    if name not in ENV_NAMES:
        raise ValueError(f"Unknown environment {name!r}; expected one of {ENV_NAMES}.")
    task = get_task(name)
    steps = _check_max_steps(max_steps, task.max_episode_steps)
    config = NoiseConfig.parse(noise)
    draws = TransitionNoise.for_task(name, config, seed) if config.active else None
    base: EnvBase
    if name in ("mountaincar", "acrobot"):
        env_id = "MountainCarContinuous-v0" if name == "mountaincar" else ACROBOT_ENV_ID
        if draws is None:
            base = GymEnv(env_id, max_episode_steps=steps, device=device)
        else:
            noisy = NoisyTransitions(gym.make(env_id, max_episode_steps=steps), name, draws)
            base = GymWrapper(noisy, device=device)
        transform = Compose(StepCounter(max_steps=steps))
    else:  # swingup
        # The StepCounter is the only time limit; dm_control's own is switched off.
        with warnings.catch_warnings():
            # With MUJOCO_GL unset, dm_control's import probes GLFW and warns when no X display
            # exists; state-only use never renders.
            warnings.filterwarnings("ignore", message=r".*DISPLAY environment variable is missing")
            if draws is None:
                base = DMControlEnv("cartpole", "swingup", time_limit=float("inf"), device=device)
            else:
                base = DMControlWrapper(make_noisy_cartpole(draws), device=device)
        transform = Compose(
            DoubleToFloat(),
            # dm_control: position = [x, cos θ, sin θ], velocity = [ẋ, θ̇].
            CatTensors(in_keys=["position", "velocity"], out_key="observation"),
            StepCounter(max_steps=steps),
        )
    env = TransformedEnv(base, transform)
    env.max_steps = steps
    env.transition_noise = draws
    if seed is not None:
        env.set_seed(seed)
    return env


def _no_noise(noise: NoiseConfig | Mapping | None, what: str) -> None:
    if NoiseConfig.parse(noise).active:
        raise ValueError(
            f"transition noise is implemented for {', '.join(ENV_NAMES)} only, not for {what}; "
            "set env.noise.family=none (or drop env.noise)"
        )


def make_gym_env(
    env_id: str,
    seed: int | None = None,
    *,
    max_steps: int,
    device: torch.device | str = "cpu",
    noise: NoiseConfig | Mapping | None = None,
    **kwargs,
) -> TransformedEnv:
    """Any gymnasium env with a ``Box`` observation as a TorchRL env laid out like
    :func:`make_env`'s: a float32 ``"observation"``, ``"action"``, ``"step_count"`` and the
    episode cap ``max_steps`` (a :class:`~torchrl.envs.StepCounter`; ``truncated``).

    Name it in an env config as ``make: {_target_: torchrl_oscar.envs.make_gym_env,
    env_id: Pendulum-v1, _partial_: true}``; the training loop calls it with ``seed``,
    ``max_steps`` and ``device``.

    Args:
        env_id: the gymnasium id (``"Pendulum-v1"``, or your own registered id).
        seed: seed of the env's random generator; ``None`` leaves it unseeded.
        max_steps: episode length cap; also exposed as ``env.max_steps``.
        device: device of the returned tensors.
        noise: transition noise is not implemented here: ``None`` or family ``"none"`` only.
        **kwargs: passed on to ``gymnasium.make`` (e.g. ``g=9.81`` for Pendulum).

    Examples:
        >>> env = make_gym_env("Pendulum-v1", seed=0, max_steps=5)
        >>> env.rollout(10)["next", "observation"].shape, env.action_spec.space.high
        (torch.Size([5, 3]), tensor([2.]))
    """
    _no_noise(noise, env_id)
    if max_steps is None:
        raise ValueError("`max_steps` is required (the env config's max_steps or the task's).")
    steps = _check_max_steps(max_steps, 0)
    base = GymWrapper(gym.make(env_id, max_episode_steps=steps, **kwargs), device=device)
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(max_steps=steps)))
    env.max_steps = steps
    env.transition_noise = None
    if seed is not None:
        env.set_seed(seed)
    return env


def make_dm_control_env(
    domain_name: str,
    task_name: str,
    seed: int | None = None,
    *,
    max_steps: int,
    device: torch.device | str = "cpu",
    observation_keys: tuple[str, ...] | list[str] = ("position", "velocity"),
    noise: NoiseConfig | Mapping | None = None,
) -> TransformedEnv:
    """A dm_control suite task as a TorchRL env laid out like :func:`make_env`'s: float32
    ``"observation"`` = the concatenation of ``observation_keys`` (in order), ``"action"``,
    ``"step_count"``; dm_control's own time limit is off, ``max_steps`` alone ends an episode.

    Args:
        domain_name, task_name: the suite's names (``"cartpole"``, ``"balance"``).
        seed: seed of the task's random generator; ``None`` leaves it unseeded.
        max_steps: episode length cap; also exposed as ``env.max_steps``.
        device: device of the returned tensors.
        observation_keys: the dm_control observation entries that make ``"observation"``.
        noise: transition noise is not implemented here: ``None`` or family ``"none"`` only.

    Examples:
        >>> env = make_dm_control_env("cartpole", "balance", seed=0, max_steps=5)
        >>> env.rollout(10)["next", "observation"].shape
        torch.Size([5, 5])
    """
    _no_noise(noise, f"{domain_name}/{task_name}")
    if max_steps is None:
        raise ValueError("`max_steps` is required (the env config's max_steps or the task's).")
    steps = _check_max_steps(max_steps, 0)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*DISPLAY environment variable is missing")
        base = DMControlEnv(domain_name, task_name, time_limit=float("inf"), device=device)
    transform = Compose(
        DoubleToFloat(),
        CatTensors(in_keys=list(observation_keys), out_key="observation"),
        StepCounter(max_steps=steps),
    )
    env = TransformedEnv(base, transform)
    env.max_steps = steps
    env.transition_noise = None
    if seed is not None:
        env.set_seed(seed)
    return env
