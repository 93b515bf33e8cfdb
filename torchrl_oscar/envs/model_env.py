"""OSCAR's imagined environment: a batch of states, each stepped by its own sampled model.

The state of each of the ``b`` imagined environments is ``s`` plus the model ``W`` that steps
it, so the critic can read the extended state ``s ‖ vec(W)`` (the paper's ``s_w``). Keys:

- ``"observation"`` ``[b, p_S]``: the imagined state.
- ``"W"`` ``[b, p_S, d]``: the model paired with the state; a transition reads
  ``(s_t ‖ m_t, a_t, r_t, s_{t+1} ‖ m_t)`` (Algorithm 2, line 30), so ``("next", "W")`` is the
  model that produced ``s_{t+1}``.
- ``"W_acting"`` ``[b, p_S, d]``: the model the policy acts on (``m′``, Algorithm 2 lines
  21–25: "act as if in a similar model"); equal to the upcoming ``W`` when switched off.
  ``m′`` is an independent draw from the ball, as in the paper (``b`` more models ``M′``),
  rather than a permutation of the batch's own models.
- ``"W_upcoming"`` ``[b, p_S, d]`` (step resampling only): the model of the next step, drawn in
  advance so that ``W_acting`` can equal it when acting models are off.

A policy acts with ``in_keys=["observation", "W_acting"]``; SAC's actor and critics read
``["observation", "W"]`` (see :mod:`torchrl_oscar.agents`). The world model is a
``TensorDictSequential``: model sampler → ``W φ(s, a)`` → (cos, sin) renormalisation →
non-finite guard → known reward → goal / limits. It writes ``done``, ``terminated`` and
``truncated``. A row whose prediction (or action) is not finite keeps its state, earns reward 0
and terminates, so no NaN or Inf reaches a reward, a ``"next"`` entry or a replay buffer.

The networks read these keys directly (:func:`torchrl_oscar.agents.make_actor` flattens and
concatenates ``s`` and ``W``); no concatenated key is stored.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal, Protocol

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, ModelBasedEnvBase

from torchrl_oscar.library import FeatureLibrary
from torchrl_oscar.modules import ModelSampler
from torchrl_oscar.modules.sindy import predict_next
from torchrl_oscar.tasks import Task

__all__ = [
    "OscarModelEnv",
    "ReplayBufferStartStates",
    "StartStates",
    "TensorStartStates",
]

Resample = Literal["step", "episode"]
OnLimits = Literal["terminate", "truncate"]
ON_LIMITS: tuple[OnLimits, ...] = ("terminate", "truncate")
_PREDICTED = "_predicted_observation"
_NONFINITE = "_nonfinite"


class StartStates(Protocol):
    """Where imagined episodes start: ``n -> [n, p_S]`` states (e.g. the real replay buffer)."""

    def __call__(self, n: int) -> torch.Tensor: ...


class ReplayBufferStartStates:
    """Start states sampled from a TorchRL replay buffer of real transitions.

    Args:
        buffer: a ``TensorDictReplayBuffer`` (or any buffer whose ``sample(n)`` returns a
            tensordict).
        key: the entry holding the states.
    """

    def __init__(self, buffer, key: str = "observation") -> None:
        self.buffer = buffer
        self.key = key

    def __call__(self, n: int) -> torch.Tensor:
        if len(self.buffer) == 0:
            raise RuntimeError("the replay buffer is empty: collect real data before imagining")
        return self.buffer.sample(n).get(self.key)


class TensorStartStates:
    """Start states drawn uniformly (with replacement) from the rows of a tensor."""

    def __init__(self, states: torch.Tensor, generator: torch.Generator | None = None) -> None:
        if states.ndim != 2 or states.shape[0] == 0:
            raise ValueError(f"states must be a non-empty [N, p_S] tensor, got {states.shape}")
        self.states = states
        self.generator = generator

    def __call__(self, n: int) -> torch.Tensor:
        idx = torch.randint(self.states.shape[0], (n,), generator=self.generator)
        return self.states[idx.to(self.states.device)]


class _PredictNext(torch.nn.Module):
    """``W φ(s, a)`` with one model per row."""

    def __init__(self, library: FeatureLibrary) -> None:
        super().__init__()
        self.library = library

    def forward(self, obs: torch.Tensor, action: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return predict_next(self.library, obs, action, w)


def _finite_guard(
    obs: torch.Tensor, action: torch.Tensor, predicted: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Flag rows whose action or prediction is not finite; they keep the current state.

    The current state is always finite (start states are checked at reset and every step
    keeps a finite state), so nothing non-finite is ever written under ``"next"``.
    """
    finite = torch.isfinite(predicted).all(-1, keepdim=True)
    finite = finite & torch.isfinite(action).all(-1, keepdim=True)
    return torch.where(finite, predicted, obs), ~finite


def _guard_reward(reward: torch.Tensor, nonfinite: torch.Tensor) -> torch.Tensor:
    """A diverged row earns 0 (its episode ends there); never NaN or Inf."""
    return torch.where(nonfinite | ~torch.isfinite(reward), torch.zeros_like(reward), reward)


class OscarModelEnv(ModelBasedEnvBase):
    """``b`` imagined environments, each stepped by a model sampled from the confidence ball.

    With one sampler per seed (K seeds trained in one process) the batch is ``[K, b]``: row
    ``k`` draws its models from seed ``k``'s ball and starts from seed ``k``'s states.

    The specs come from the real env (``env=``): the action spec (bounds, dtype) is its
    ``action_spec``, the state width its ``"observation"``'s, checked against ``task``; the
    model entries' ``[p_S, d]`` come from the library. Without ``env`` the action bounds are the
    task's ``action_low``/``action_high`` (the paper's tasks carry them for that case).

    Args:
        task: the dynamics record (known reward, goal, limits, angle pairs, clamp).
        sampler: draws models from the confidence ball (its ``scale`` is λ, its ``mode`` the
            sampling rule); a sequence of K samplers for a ``[K, b]`` batch.
        start_states: where episodes start (the training loop passes the real replay buffer);
            a sequence of K of them with K samplers.
        batch_size: number of imagined environments ``b`` (per seed).
        library: the feature library of the models (default: ``task.library``).
        resample: ``"step"`` (the paper: every imagined step uses fresh models for the states
            that continue) or ``"episode"`` (one model per imagined episode).
        acting_model: act on an independently sampled model ``m′`` (Algorithm 2, lines 21–25);
            ``False`` acts on the model that steps the state.
        on_limits: what leaving the Table-1 limits does. ``"terminate"``: the step is
            *terminal* (``terminated``, no bootstrap in the critic's target), as the authors'
            code does; ``"truncate"``: it is ``truncated`` (the target bootstraps), as the
            paper's Appendix D text says ("truncated, and the surrogate environment is
            reset"). Either way the env resets that row. Non-finite states are always
            terminal, and replaced by the previous state so that nothing non-finite leaves
            the env.
        env: the real env (any TorchRL env with ``"observation"`` and ``"action"`` entries,
            transformed or not), read for its specs only; ``None``: the task's action bounds.
        clamp_physics: apply the real simulator's own state clipping (``task.clamp``, e.g.
            MountainCar's left wall and speed limit) to each predicted state, before the
            limits are checked. Off by default: the paper ends imagined episodes at the
            Table 1 limits instead.
        device: device of the env.

    Examples:
        >>> import torch
        >>> from torchrl_oscar import ConfidenceBall, ModelSampler, get_task
        >>> task = get_task("mountaincar")
        >>> ball = ConfidenceBall(n_features=28, n_states=2)
        >>> ball.update(torch.randn(100, 28), torch.randn(100, 2) * 0.01)
        >>> env = OscarModelEnv(task, ModelSampler(ball, scale=0.1, seed=0),
        ...                     TensorStartStates(torch.tensor([[-0.5, 0.0]])), batch_size=4)
        >>> env.rollout(3, break_when_any_done=False)["next", "W"].shape
        torch.Size([4, 3, 2, 28])
    """

    def __init__(
        self,
        task: Task,
        sampler: ModelSampler | Sequence[ModelSampler],
        start_states: StartStates | Callable[[int], torch.Tensor] | Sequence[StartStates],
        batch_size: int,
        *,
        library: FeatureLibrary | None = None,
        resample: Resample = "step",
        acting_model: bool = True,
        on_limits: OnLimits = "terminate",
        clamp_physics: bool = False,
        env: EnvBase | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        if int(batch_size) < 1:
            raise ValueError(f"batch_size (b) must be >= 1, got {batch_size}")
        if resample not in ("step", "episode"):
            raise ValueError(f"resample must be 'step' or 'episode', got {resample!r}")
        if on_limits not in ON_LIMITS:
            raise ValueError(f"on_limits must be one of {ON_LIMITS}, got {on_limits!r}")
        library = task.library if library is None else library
        n_states, n_actions = task.obs_dim, task.action_dim
        action_low, action_high = _action_bounds(task, env)
        per_seed = not isinstance(sampler, ModelSampler)
        samplers = list(sampler) if per_seed else [sampler]
        starts = list(start_states) if per_seed else [start_states]
        if not samplers or len(starts) != len(samplers):
            raise ValueError(
                f"need one start-state source per sampler, got {len(samplers)} samplers and "
                f"{len(starts)} start-state sources"
            )
        for s in samplers:
            if s.dtype != torch.float32:
                raise ValueError(
                    f"the sampler draws {s.dtype} models; the model env runs in float32 "
                    "(pass ModelSampler(..., dtype=torch.float32))"
                )
        ball = samplers[0].ball
        if library.n_inputs != n_states + n_actions:
            raise ValueError(
                f"library takes {library.n_inputs} inputs but task {task.name!r} has "
                f"{n_states} states + {n_actions} actions"
            )
        if (ball.n_states, ball.n_features) != (n_states, library.n_features):
            raise ValueError(
                f"the ball holds W of shape [{ball.n_states}, {ball.n_features}] but the task and "
                f"library need [{n_states}, {library.n_features}]"
            )
        world_model = _make_world_model(
            task,
            samplers if per_seed else sampler,
            library,
            resample,
            bool(acting_model),
            on_limits,
            bool(clamp_physics),
        )
        seeds = (len(samplers),) if per_seed else ()
        super().__init__(
            world_model, device=device, batch_size=torch.Size([*seeds, int(batch_size)])
        )
        self.task = task
        #: the samplers, one per seed (one, for an unseeded ``[b]`` batch)
        self.samplers = samplers
        self.sampler = samplers[0]
        self.library = library
        self.start_states = start_states
        self._starts = starts
        self.resample: Resample = resample
        self.acting_model = bool(acting_model)
        self.on_limits: OnLimits = on_limits
        self.clamp_physics = bool(clamp_physics)
        self._make_specs(task, library, action_low, action_high)

    # ------------------------------------------------------------ construction
    @property
    def model_keys(self) -> list[str]:
        """The model entries carried with each state."""
        return ["W", "W_acting"] + (["W_upcoming"] if self.resample == "step" else [])

    def _make_specs(
        self,
        task: Task,
        library: FeatureLibrary,
        action_low: torch.Tensor,
        action_high: torch.Tensor,
    ) -> None:
        b = self.batch_size
        p, d = task.obs_dim, library.n_features
        obs = {"observation": Unbounded((*b, p), dtype=torch.float32, device=self.device)}
        for key in self.model_keys:
            obs[key] = Unbounded((*b, p, d), dtype=torch.float32, device=self.device)
        self.observation_spec = Composite(obs, shape=b, device=self.device)
        self.action_spec = Bounded(
            low=action_low.expand(*b, task.action_dim),
            high=action_high.expand(*b, task.action_dim),
            shape=(*b, task.action_dim),
            dtype=torch.float32,
            device=self.device,
        )
        self.reward_spec = Unbounded((*b, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, (*b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=b
        )

    # ---------------------------------------------------------------- dynamics
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.resample == "step":
            # Pair the state with the model that steps it in the stored transition.
            tensordict.set("W", tensordict.get("W_upcoming"))
        out = self.world_model(tensordict.clone(recurse=False))
        keys = ["observation", *self.model_keys, "reward", "done", "terminated", "truncated"]
        return out.select(*keys)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        batch = self.batch_size
        n_seeds, b = len(self.samplers), batch[-1]
        mask = None if tensordict is None else tensordict.get("_reset", None)
        p, d = self.task.obs_dim, self.library.n_features
        out = TensorDict(
            {
                "observation": torch.zeros(n_seeds, b, p, device=self.device),
                **{k: torch.zeros(n_seeds, b, p, d, device=self.device) for k in self.model_keys},
            },
            batch_size=[n_seeds, b],
            device=self.device,
        )
        resets = (
            torch.ones(n_seeds, b, dtype=torch.bool, device=self.device)
            if mask is None
            else mask.reshape(n_seeds, b, -1).any(-1)
        )
        for k, (sampler, start_states) in enumerate(zip(self.samplers, self._starts, strict=True)):
            rows = resets[k].nonzero().squeeze(-1)
            n = int(rows.numel())
            if not n:
                continue
            states = torch.as_tensor(start_states(n)).to(self.device, torch.float32)
            if states.shape != (n, p):
                raise ValueError(
                    f"start_states({n}) returned shape {tuple(states.shape)}, expected ({n}, {p})"
                )
            bad = int((~torch.isfinite(states).all(-1)).sum())
            if bad:
                raise ValueError(f"start_states({n}) returned {bad} rows with NaN or Inf")
            models = sampler.sample(n).to(self.device)
            acting = sampler.sample(n).to(self.device) if self.acting_model else models
            seed_rows = out[k]
            seed_rows["observation"][rows] = states
            seed_rows["W"][rows] = models
            seed_rows["W_acting"][rows] = acting
            if self.resample == "step":
                seed_rows["W_upcoming"][rows] = models
        out = out.reshape(batch)
        flag = torch.zeros(*batch, 1, dtype=torch.bool, device=self.device)
        out.update({"done": flag, "terminated": flag.clone(), "truncated": flag.clone()})
        return out

    def _set_seed(self, seed: int | None) -> None:
        """Seeds the samplers' private generators (seed ``k``'s with ``seed + k``; start states
        follow their sources' RNG)."""
        if seed is not None:
            for k, sampler in enumerate(self.samplers):
                sampler.reseed(int(seed) + k)


def _action_bounds(task: Task, env: EnvBase | None) -> tuple[torch.Tensor, torch.Tensor]:
    """The action bounds, float32 ``[p_A]``: the real env's (checked against the task's
    widths) or, without an env, the task's own."""
    if env is None:
        if task.action_low is None:
            raise ValueError(
                f"task {task.name!r} carries no action bounds: pass the real env (env=...) so "
                "the model env takes its action spec from it"
            )
        return torch.tensor(task.action_low), torch.tensor(task.action_high)
    observation = env.observation_spec_unbatched.get("observation", None)
    if observation is None or tuple(observation.shape[-1:]) != (task.obs_dim,):
        shape = None if observation is None else tuple(observation.shape)
        raise ValueError(
            f"the real env's 'observation' has shape {shape}, but task {task.name!r} has "
            f"{task.obs_dim} states"
        )
    action = env.action_spec_unbatched
    if tuple(action.shape) != (task.action_dim,) or not isinstance(action, Bounded):
        raise ValueError(
            f"the real env's action spec is {type(action).__name__} of shape "
            f"{tuple(action.shape)}; task {task.name!r} needs a bounded [{task.action_dim}] action"
        )
    low, high = action.space.low, action.space.high
    return low.detach().to("cpu", torch.float32), high.detach().to("cpu", torch.float32)


def _same(x: torch.Tensor) -> torch.Tensor:
    return x


class _Termination(torch.nn.Module):
    """Goal, Table-1 limits and non-finite states → ``terminated``, ``truncated``, ``done``."""

    def __init__(self, task: Task, on_limits: OnLimits) -> None:
        super().__init__()
        self.task = task
        self.on_limits = on_limits

    def forward(
        self, predicted: torch.Tensor, nonfinite: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        goal = self.task.terminated(predicted)
        outside = self.task.out_of_limits(predicted)
        if self.on_limits == "terminate":
            terminated, truncated = goal | outside | nonfinite, torch.zeros_like(goal)
        else:
            terminated = goal | nonfinite
            truncated = outside & ~terminated
        return terminated, truncated, terminated | truncated


class _SampleEachSeed(TensorDictModuleBase):
    """Fresh models for a ``[K, b]`` batch: row ``k`` from seed ``k``'s sampler."""

    def __init__(self, samplers: Sequence[ModelSampler], out_key: NestedKey) -> None:
        super().__init__()
        self.samplers = list(samplers)
        self.in_keys = []
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = tensordict.batch_size[-1]
        models = torch.stack([s.sample(n) for s in self.samplers])
        tensordict.set(self.out_keys[0], models.to(tensordict.device or models.device))
        return tensordict


def _make_world_model(
    task: Task,
    sampler: ModelSampler | Sequence[ModelSampler],
    library: FeatureLibrary,
    resample: Resample,
    acting_model: bool,
    on_limits: OnLimits,
    clamp_physics: bool,
) -> TensorDictSequential:
    """Model sampler → W φ(s, a) → renormalise → finite guard → reward → goal / limits."""
    modules: list[TensorDictModule] = []

    def sampling_to(key: str) -> TensorDictModuleBase:
        if isinstance(sampler, ModelSampler):
            return sampler.writing_to(key)
        return _SampleEachSeed(sampler, key)

    if resample == "step":
        # Models of the *next* step; this step's model is W (set from W_upcoming in _step).
        modules.append(sampling_to("W_upcoming"))
        if acting_model:
            modules.append(sampling_to("W_acting"))
        else:
            modules.append(TensorDictModule(_same, ["W_upcoming"], ["W_acting"]))
    modules += [
        TensorDictModule(_PredictNext(library), ["observation", "action", "W"], [_PREDICTED]),
        TensorDictModule(task.renormalize, [_PREDICTED], [_PREDICTED]),
        *([TensorDictModule(task.clamp, [_PREDICTED], [_PREDICTED])] if clamp_physics else []),
        TensorDictModule(
            _finite_guard, ["observation", "action", _PREDICTED], [_PREDICTED, _NONFINITE]
        ),
        TensorDictModule(task.reward, ["observation", "action", _PREDICTED], ["reward"]),
        TensorDictModule(_guard_reward, ["reward", _NONFINITE], ["reward"]),
        TensorDictModule(
            _Termination(task, on_limits),
            [_PREDICTED, _NONFINITE],
            ["terminated", "truncated", "done"],
        ),
        TensorDictModule(_same, [_PREDICTED], ["observation"]),
    ]
    return TensorDictSequential(*modules)
