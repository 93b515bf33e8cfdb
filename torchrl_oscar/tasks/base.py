"""The :class:`Task` record and the torch helpers shared by the task modules.

A task is data plus batched torch functions: the known reward ``r(s, a, s')``, the task's own
termination (the goal), the physical limits that end an imagined episode (paper Table 1), the
``(cos, sin)`` pairs to renormalise after a model step, the simulator's own clipping, the SINDy
feature library and the default episode length. Everything here depends on torch only, so a
model-based env can evaluate rewards and limits on a batch of imagined states without touching
the real simulator. The training settings (λ, batch, learning rates, budgets) are not part of a
task: they live in ``conf/paper/<env>_<algo>.yaml``. The specs (action bounds, dtypes) come from
the real env (:class:`torchrl_oscar.envs.OscarModelEnv` reads them from it).

A task of your own is a :class:`Task` built by a function of your own module, named in
``conf/env/<name>.yaml`` as ``task: {_target_: my_module.my_task}`` (``docs/own_system.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

__all__ = ["Task", "tolerance"]

RewardFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
StateFn = Callable[[torch.Tensor], torch.Tensor]

_SIGMOIDS = ("gaussian", "quadratic")


def tolerance(
    x: torch.Tensor,
    bounds: tuple[float, float] = (0.0, 0.0),
    margin: float = 0.0,
    sigmoid: str = "gaussian",
    value_at_margin: float = 0.1,
) -> torch.Tensor:
    """Torch port of ``dm_control.utils.rewards.tolerance`` (the sigmoids cartpole uses).

    Returns 1 inside ``bounds`` and decays with the distance to the nearest bound, reaching
    ``value_at_margin`` at distance ``margin``. Only the ``"gaussian"`` and ``"quadratic"``
    sigmoids are ported: they are the ones dm_control's cartpole reward uses.

    Args:
        x: values, any shape.
        bounds: inclusive ``(lower, upper)`` target interval.
        margin: distance at which the output equals ``value_at_margin``; 0 gives an indicator.
        sigmoid: ``"gaussian"`` or ``"quadratic"``.
        value_at_margin: output at distance ``margin`` from the interval.

    Returns:
        A tensor shaped like ``x``, with values in ``[0, 1]``.

    Examples:
        >>> tolerance(torch.tensor([0.0, 2.0]), margin=2.0)
        tensor([1.0000, 0.1000])
    """
    lower, upper = bounds
    if lower > upper:
        raise ValueError(f"Lower bound must be <= upper bound, got bounds={bounds}.")
    if margin < 0:
        raise ValueError(f"`margin` must be non-negative, got {margin}.")
    if sigmoid not in _SIGMOIDS:
        raise ValueError(f"Unsupported sigmoid {sigmoid!r}; expected one of {_SIGMOIDS}.")
    in_bounds = (lower <= x) & (x <= upper)
    one = torch.ones_like(x)
    if margin == 0:
        return torch.where(in_bounds, one, torch.zeros_like(x))
    d = torch.where(x < lower, lower - x, x - upper) / margin
    if sigmoid == "gaussian":
        if not 0 < value_at_margin < 1:
            raise ValueError(f"`value_at_margin` must be in (0, 1), got {value_at_margin}.")
        scale = math.sqrt(-2.0 * math.log(value_at_margin))
        value = torch.exp(-0.5 * (d * scale) ** 2)
    else:  # quadratic
        if not 0 <= value_at_margin < 1:
            raise ValueError(f"`value_at_margin` must be in [0, 1), got {value_at_margin}.")
        scaled = d * math.sqrt(1.0 - value_at_margin)
        value = torch.where(scaled.abs() < 1, 1 - scaled**2, torch.zeros_like(x))
    return torch.where(in_bounds, one, value)


@dataclass(frozen=True, kw_only=True)
class Task:
    """One task (the dynamics record): known reward, goal, limits, angle pairs, clamp, library.

    All functions are batched over leading dimensions and take the observation layout of the
    real env (key ``"observation"``) and its action (key ``"action"``). Every field is a keyword
    argument; only the first eight are required.

    Attributes:
        name: the task's name (``env.name`` in a run's config and its ``run.json``); for the
            paper's tasks, the name :func:`get_task` and ``make_env`` accept.
        observation_names: one name per observation dimension.
        action_dim: action dimension.
        limits_low: per observation dimension, the lowest state an imagined episode may reach
            (``-inf`` when unbounded). The bounds are closed: a state exactly on a bound is
            inside (real states are clamped exactly onto some bounds).
        limits_high: per observation dimension, the highest allowed state (``inf``: unbounded).
        angle_pairs: ``(cos_index, sin_index)`` pairs renormalised onto the unit circle.
        reward_fn: ``(obs, action, next_obs) -> [..., 1]`` reward of the real environment.
        terminated_fn: ``next_obs -> [..., 1]`` bool, the real task's own termination.
        library_fn: builds a fresh SINDy feature module on ``cat(obs, action)``.
        max_episode_steps: the real episode length (the default of ``env.max_steps``; the
            step limit :meth:`reached_goal` reads), or ``None`` where the env config must set it.
        action_low, action_high: per action dimension, the bounds of the action: only a
            fallback for an :class:`~torchrl_oscar.envs.OscarModelEnv` built without a real env
            (``env=``), which otherwise reads them from the real env's action spec; ``None``
            (the default) for tasks that leave them to the env.
        clamp_fn: ``next_obs -> next_obs``, the real simulator's own state clipping (e.g.
            MountainCar's wall and speed limit), or ``None`` where the simulator clips nothing
            we model. Used by the model env only when asked (``clamp_physics=True``).
        progress_fn: ``obs -> [..., 1]``, how far a state is towards the goal: 0 at the
            task's rest state, 1 on the goal's threshold; ``None`` where the task has no goal
            state. Diagnostic only (how far imagined rollouts get), never a reward.
        solved_return: the bar for "episodes until solved": the first real episode whose return
            (training or evaluation) reaches it; ``None`` where the task has no such bar.
            Gymnasium's ``reward_threshold`` bars average 100 episodes; ours is one episode.
        best_return_without_goal: the highest return a real episode that never reaches the goal
            can have (Acrobot: -1 on each of its 500 steps; MountainCar: 0, since only the goal
            pays), so that an episode that runs to the step limit and returns more reached the
            goal on its last step (:meth:`reached_goal`); ``None`` where the reward cannot tell.

    Examples:
        >>> from torchrl_oscar.tasks import get_task
        >>> task = get_task("mountaincar")
        >>> obs = torch.tensor([[-0.5, 0.0]])
        >>> task.reward(obs, torch.tensor([[1.0]]), obs)
        tensor([[-0.1000]])
        >>> task.out_of_limits(torch.tensor([[-0.5, 0.08]]))
        tensor([[True]])
    """

    name: str
    observation_names: tuple[str, ...]
    action_dim: int
    limits_low: tuple[float, ...]
    limits_high: tuple[float, ...]
    reward_fn: RewardFn
    terminated_fn: StateFn
    library_fn: Callable[[], nn.Module]
    angle_pairs: tuple[tuple[int, int], ...] = ()
    max_episode_steps: int | None = None
    action_low: tuple[float, ...] | None = None
    action_high: tuple[float, ...] | None = None
    clamp_fn: StateFn | None = None
    progress_fn: StateFn | None = None
    solved_return: float | None = None
    best_return_without_goal: float | None = None

    def __post_init__(self) -> None:
        n = self.obs_dim
        if len(self.limits_low) != n or len(self.limits_high) != n:
            raise ValueError(
                f"Task {self.name!r}: limits must have {n} entries, got "
                f"{len(self.limits_low)} and {len(self.limits_high)}."
            )
        if (self.action_low is None) != (self.action_high is None):
            raise ValueError(f"Task {self.name!r}: give both action bounds or neither.")
        if self.action_low is not None and (
            len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim
        ):
            raise ValueError(
                f"Task {self.name!r}: action bounds must have {self.action_dim} entries."
            )
        steps = self.max_episode_steps
        bad = isinstance(steps, bool) or not isinstance(steps, int) or steps < 1
        if steps is not None and bad:
            raise ValueError(
                f"Task {self.name!r}: max_episode_steps must be a positive int or None, got "
                f"{steps!r}."
            )
        for pair in self.angle_pairs:
            if len(pair) != 2 or not all(0 <= i < n for i in pair):
                raise ValueError(f"Task {self.name!r}: bad angle pair {pair} for {n} dims.")

    @property
    def obs_dim(self) -> int:
        """Observation (state) dimension."""
        return len(self.observation_names)

    @property
    def library(self) -> nn.Module:
        """A fresh SINDy feature library on ``cat(obs, action)`` (built on each access)."""
        return self.library_fn()

    def _check(self, tensor: torch.Tensor, dim: int, what: str) -> None:
        if not isinstance(tensor, torch.Tensor):
            raise TypeError(f"{what} must be a torch.Tensor, got {type(tensor).__name__}.")
        if tensor.ndim == 0 or tensor.shape[-1] != dim:
            raise ValueError(
                f"Task {self.name!r}: {what} must have shape [..., {dim}], "
                f"got {tuple(tensor.shape)}."
            )

    def reward(
        self, obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor
    ) -> torch.Tensor:
        """The real environment's reward ``r(s, a, s')``, shape ``[..., 1]``, dtype of ``next_obs``.

        Args:
            obs: states ``[..., obs_dim]``.
            action: actions ``[..., action_dim]`` (as sent to the env, not clipped).
            next_obs: next states ``[..., obs_dim]``.
        """
        self._check(obs, self.obs_dim, "obs")
        self._check(action, self.action_dim, "action")
        self._check(next_obs, self.obs_dim, "next_obs")
        return self.reward_fn(obs, action, next_obs).to(next_obs.dtype)

    def terminated(self, next_obs: torch.Tensor) -> torch.Tensor:
        """The real task's own termination (goal reached), bool ``[..., 1]``."""
        self._check(next_obs, self.obs_dim, "next_obs")
        return self.terminated_fn(next_obs)

    def progress(self, obs: torch.Tensor) -> torch.Tensor | None:
        """How far ``obs`` is towards the goal (0: rest state, 1: goal), ``[..., 1]``; ``None``
        where the task has no ``progress_fn``."""
        self._check(obs, self.obs_dim, "obs")
        return None if self.progress_fn is None else self.progress_fn(obs).to(obs.dtype)

    def reached_goal(self, episode_return: float, length: int) -> bool | None:
        """Whether a real episode (its return and length, e.g. a ``results.csv`` row) reached
        the goal: it ended before the step limit (the real task terminates at the goal), or ran
        to the limit and returned more than ``best_return_without_goal``. ``None`` where the
        task has no goal state (``progress_fn is None``: Swing-up).

        Examples:
            >>> from torchrl_oscar.tasks import get_task
            >>> acrobot = get_task("acrobot")
            >>> acrobot.reached_goal(-180.0, 181), acrobot.reached_goal(-499.0, 500)
            (True, True)
            >>> acrobot.reached_goal(-500.0, 500), get_task("swingup").reached_goal(300.0, 1000)
            (False, None)
        """
        if self.progress_fn is None:
            return None
        if self.max_episode_steps is None:
            raise ValueError(f"Task {self.name!r} has no max_episode_steps to compare with.")
        if length < self.max_episode_steps:
            return True
        bound = self.best_return_without_goal
        return bound is not None and episode_return > bound

    def out_of_limits(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Whether a state leaves the physical limits (paper Table 1) or is not finite.

        Returns:
            bool ``[..., 1]``: ``True`` where any dimension is below ``limits_low``, above
            ``limits_high``, NaN or infinite.
        """
        self._check(next_obs, self.obs_dim, "next_obs")
        low = torch.tensor(self.limits_low, dtype=next_obs.dtype, device=next_obs.device)
        high = torch.tensor(self.limits_high, dtype=next_obs.dtype, device=next_obs.device)
        inside = (next_obs >= low) & (next_obs <= high) & torch.isfinite(next_obs)
        return ~inside.all(dim=-1, keepdim=True)

    def clamp(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Apply the real simulator's state clipping (identity where it has none)."""
        self._check(next_obs, self.obs_dim, "next_obs")
        return next_obs if self.clamp_fn is None else self.clamp_fn(next_obs)

    def renormalize(self, obs: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
        """Project each ``(cos, sin)`` pair of ``obs`` onto the unit circle (out of place).

        A pair of norm below ``eps`` is left unchanged rather than divided by ~0.

        Examples:
            >>> from torchrl_oscar.tasks import get_task
            >>> get_task("swingup").renormalize(torch.tensor([0.1, 0.0, 2.0, 0.3, 0.4]))
            tensor([0.1000, 0.0000, 1.0000, 0.3000, 0.4000])
        """
        self._check(obs, self.obs_dim, "obs")
        if not self.angle_pairs:
            return obs
        idx = torch.tensor(self.angle_pairs, device=obs.device)  # [n_pairs, 2]
        pairs = obs[..., idx]  # [..., n_pairs, 2]
        norm = pairs.norm(dim=-1, keepdim=True)
        pairs = torch.where(norm > eps, pairs / norm.clamp_min(eps), pairs)
        out = obs.clone()
        out[..., idx] = pairs
        return out
