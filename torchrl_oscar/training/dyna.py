"""The Dyna loop of OSCAR (Algorithm 2), SINDy-SAC and SAC — one function, top to bottom.

It trains K >= 1 seeds of one config side by side (``seed=[0,1,2]``; a single seed is K = 1):
each phase below runs for every seed, with the SAC updates of all seeds batched into one
(:class:`~torchrl_oscar.agents.SACLearner`) and the imagined envs one ``[K, b]`` batch.

Per real episode:

1. collect one real episode with TorchRL's ``Collector`` (random policy for the warm-up
   episodes, then the policy on ``s ‖ Ŵ``); SAC updates once per real step here;
2. model-based algorithms: measure the current SINDy model on the new (held-out) episode,
   feed the ball with the model's predictions (Algorithm 2, lines 12–13); after the warm-up,
   fit SINDy and feed the ball with all warm-up data (lines 3–7);
3. imagination: ``N_m`` steps of the model env, each followed by one SAC update (OSCAR: on the
   imagined batch itself; SINDy-SAC: from the imagined replay buffer), lines 17–31;
4. refit SINDy on all real data (line 32);
5. evaluate, log, write the results row and the checkpoint.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from tensordict import TensorDictBase
from torchrl.checkpoint import StopOnSignal
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from torchrl_oscar.results import (
    METADATA_FILE,
    ResultsWriter,
    RunMetadata,
    git_commit,
    held_for,
    read_metadata,
    write_text_atomically,
)
from torchrl_oscar.tasks import Task, get_task
from torchrl_oscar.training.checkpointing import (
    RunCheckpoint,
    check_same_run,
    latest_checkpoint,
    resume_requested,
    run_config,
)
from torchrl_oscar.training.config import ConfigError, model_kind, seed_configs, validate
from torchrl_oscar.training.factories import (
    REAL_KEYS,
    Components,
    SeedGroup,
    make_collector,
    make_seed_group,
)
from torchrl_oscar.training.loggers import is_wandb, logger_state, make_logger

__all__ = ["RunSummary", "run", "stop_reason"]

warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torchrl(\.|$)")

#: progress (0: the task's rest state, 1: its goal) from which a state counts as near the goal
NEAR_GOAL = 0.75


@dataclass
class RunSummary:
    """What :func:`run` returns: where things are and the per-episode numbers."""

    run_dir: Path
    returns: list[float] = field(default_factory=list)
    first_losses: dict[str, float] = field(default_factory=dict)
    last_metrics: dict[str, float] = field(default_factory=dict)
    #: the signal (``"SIGTERM"``, ``"SIGINT"``) that stopped the run early, if any
    stopped_by: str | None = None
    #: why the run stopped before its last episode: ``"stop_at_return"`` or ``"held_goal"``
    #: (``stop_when_held``), ``None`` if it did not
    stop_reason: str | None = None


class PhaseTimer:
    """Wall time per named phase, reported as ``time/<phase>``."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    @contextlib.contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - start

    def metrics(self) -> dict[str, float]:
        return {f"time/{k}": v for k, v in self.seconds.items()}


@dataclass
class _Seed:
    """One seed's side of a run: its components, files, logger, checkpoint and counters."""

    cfg: DictConfig
    c: Components
    run_dir: Path
    state: dict
    checkpoint: RunCheckpoint
    results: ResultsWriter | None = None
    logger: Any = None
    collectors: dict = field(default_factory=dict)
    iterators: dict = field(default_factory=dict)
    summary: RunSummary | None = None
    started: float = 0.0
    #: this seed has finished (solved, or all episodes done) and sits out the updates
    finished: bool = False
    #: this round's episode (set while the round runs)
    episode: int = 0
    metrics: dict = field(default_factory=dict)
    episode_data: TensorDictBase | None = None


def run(cfg: DictConfig) -> RunSummary | list[RunSummary]:
    """Train the run a composed config describes (see :func:`torchrl_oscar.training.compose`).

    ``seed=3`` trains one seed in ``run_dir``; ``seed=[0,1,2]`` trains K seeds in this one
    process, each writing ``run_dir/seed<k>/`` exactly as a single-seed run writes its folder,
    with their actors and critics updated as one batched SAC step and one ``[K, b]`` imagined
    batch. Returns the run's :class:`RunSummary` (a list of them for a list of seeds).

    A SIGTERM or SIGINT (e.g. a Slurm pre-emption) lets the current episode finish, writes a
    checkpoint and returns with :attr:`RunSummary.stopped_by` set; ``resume=<run_dir>``
    continues the run from there.
    """
    validate(cfg)
    with open_dict(cfg):
        cfg.run_dir = str(cfg.run_dir)  # resolve ${now} once for every seed
    cfgs = seed_configs(cfg)
    summaries = [RunSummary(run_dir=Path(str(one.run_dir))) for one in cfgs]
    torch.set_num_threads(int(cfg.threads))
    task = get_task(cfg.env.name)
    with StopOnSignal() as stop:
        while True:
            resumes = [resume_state(one) for one in cfgs]
            going = [i for i, resume in enumerate(resumes) if resume != "done"]
            regroup = bool(going) and _train_seeds(
                cfg,
                task,
                [cfgs[i] for i in going],
                [resumes[i] for i in going],
                [summaries[i] for i in going],
                stop,
            )
            if not regroup:
                break
            for i in going:  # the next round continues every seed from its checkpoint
                with open_dict(cfgs[i]):
                    cfgs[i].resume = str(cfgs[i].run_dir)
    return summaries if not isinstance(cfg.seed, int) else summaries[0]


def _train_seeds(
    cfg: DictConfig,
    task: Task,
    cfgs: list[DictConfig],
    resumes: list[str | None],
    summaries: list[RunSummary],
    stop: StopOnSignal,
) -> bool:
    """Train these seeds (none of them done) side by side until each has finished, a signal
    came, or some seed stopped early while others go on: then ``True``, every seed
    checkpointed, so that :func:`run` rebuilds the batch without the stopped ones (a smaller
    stack costs less per update; a finished seed would otherwise ride along, masked)."""
    if cfg.compile:
        # each batch compiles its own graphs: an earlier batch's (before a regroup, or an
        # earlier job of a sequential sweep) would count against dynamo's recompile limit, 8
        # per function, past which the stacked networks silently run eager
        torch._dynamo.reset()
    group = make_seed_group(cfgs, task)  # seeds torch's RNG per seed as it builds them
    np.random.seed(cfgs[0].seed)
    seeds = [
        _start_seed(one, c, resume, summary)
        for one, c, resume, summary in zip(cfgs, group.seeds, resumes, summaries, strict=True)
    ]
    algo = cfg.algo
    model_based = model_kind(cfg) != "none"
    for seed in seeds:  # last, so the continuation draws exactly what the original would
        if not seed.finished and seed.checkpoint.resumed:
            seed.checkpoint.restore_rng()
    learner = group.learner
    first = min((s.state["episode"] for s in seeds if not s.finished), default=cfg.episodes)
    bar = tqdm(
        range(first, cfg.episodes),
        initial=first,
        total=cfg.episodes,
        disable=not cfg.progress,
        desc=f"{task.name}/{algo.name}" + (f" ×{len(seeds)} seeds" if len(seeds) > 1 else ""),
    )
    regroup = False
    for _ in bar:
        active = [s for s in seeds if not s.finished]
        if not active:
            break
        timers = {id(s): PhaseTimer() for s in active}
        for s in active:
            s.episode = s.state["episode"]
        # 1. one real episode per seed (SAC also learns here, once per real step)
        _collect_episodes(active, seeds, group, cfg, timers)
        if model_based:
            # 2. the model on held-out data, the ball (Algorithm 2, lines 3–7 and 12–13)
            first_fits = {}
            for s in active:
                with timers[id(s)]("model"):
                    first_fits[id(s)] = _update_model(s, cfg)
            # 3. imagination with SAC updates, all seeds in one batch (lines 17–31)
            n_steps = {
                id(s): _n_imagined(cfg, s.episode_data.shape[0]) if s.c.sindy.is_fitted else 0
                for s in active
            }
            started = time.perf_counter()
            imagined = _imagine(group, seeds, cfg, [n_steps.get(id(s), 0) for s in seeds])
            shared = time.perf_counter() - started
            for s in active:
                if n_steps[id(s)]:
                    timers[id(s)].seconds["imagine"] += shared
                    s.metrics.update(imagined[s.c.slot])
            # 4. refit on all real data (line 32)
            for s in active:
                refit = n_steps[id(s)] and not first_fits[id(s)] and not _model_frozen(s, cfg)
                if s.c.sindy.is_fitted and refit:
                    with timers[id(s)]("refit"):
                        _fit_on_all_real_data(s.c)
                        _write_equations(s, s.episode)
                if s.c.sindy.is_fitted:
                    s.metrics.update(_model_metrics(s.c))
        updates = learner.updates
        for s, losses in zip(seeds, learner.pop_metrics(), strict=True):
            if not s.finished:
                s.metrics.update(losses)
                s.metrics["loss/updates"] = float(updates[s.c.slot])  # SAC updates so far
        # 5. evaluation, logging, results; then the checkpoints, one stop decision for all
        for s in active:
            _finish_episode(s, cfg, timers[id(s)])
        stopping = stop.requested  # read once: a later signal is seen after the next round
        stopped_early = any(s.finished and s.state["episode"] < cfg.episodes for s in active)
        regroup = stopped_early and not stopping and any(not s.finished for s in seeds)
        for s in active:
            with timers[id(s)]("checkpoint"):
                s.checkpoint.save(s.state["episode"], force=s.finished or stopping or regroup)
        returns = [s.summary.returns[-1] for s in active]
        bar.set_postfix(ret=f"{np.mean(returns):.1f}", steps=active[0].state["env_steps"])
        if stopping:
            for s in seeds:
                s.summary.stopped_by = stop.signal_name
            break
        if regroup:
            break
    bar.close()
    for s in seeds:
        _close_seed(s)
    return regroup


# ----------------------------------------------------------------------------- phases
def resume_state(cfg: DictConfig) -> str | None:
    """``"resume"``, ``"done"`` (a sweep rerun over a finished job) or ``None`` (fresh)."""
    run_dir = Path(str(cfg.run_dir))
    if resume_requested(cfg.resume, run_dir):
        check_same_run(run_dir / "config.yaml", cfg)
        saved_state = RunCheckpoint.saved_run_state(run_dir)
        stopped = saved_state.get("finished") and _stop_still_on(cfg, saved_state)
        if saved_state["episode"] >= cfg.episodes or stopped:
            done = f"all {saved_state['episode']} episodes done (episodes={cfg.episodes})"
            if stopped and saved_state["episode"] < cfg.episodes:
                reason = saved_state.get("stop_reason") or "stop_at_return"
                done = f"stopped after episode {saved_state['episode']} ({reason})"
            print(f"{run_dir}: {done}")
            return "done"
        return "resume"
    if latest_checkpoint(run_dir) is not None:
        raise ConfigError(
            f"run_dir={str(run_dir)!r} already holds a run's checkpoint: continue it with "
            f"resume={run_dir} (or resume=auto), or choose another run_dir"
        )
    return None


def _start_seed(cfg: DictConfig, c: Components, resume: str | None, summary: RunSummary) -> _Seed:
    """Restore (on resume) and open one seed's files, logger and collectors."""
    run_dir = Path(str(cfg.run_dir))
    state: dict = {
        "episode": 0,
        "env_steps": 0,
        "wall_s": 0.0,
        "logger": {},
        "finished": False,
    }
    seed = _Seed(
        cfg=cfg,
        c=c,
        run_dir=run_dir,
        state=state,
        checkpoint=RunCheckpoint(run_dir, c, state, every=cfg.checkpoint_every),
        summary=summary,
    )
    resumed_after = None
    if resume:
        # tensors load onto the devices they were saved from and are copied into the live
        # objects (a resume may change `device`); the RNG states are drawn again later
        seed.checkpoint.restore()
        resumed_after = state["episode"]
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(run_config(cfg), run_dir / ("config_resumed.yaml" if resume else "config.yaml"))
    seed.results = ResultsWriter(
        run_dir,
        run_metadata(cfg, c.task, run_dir, resumed_after=resumed_after),
        resume_after=resumed_after,
    )
    _keep_equations_up_to(run_dir, resumed_after)
    seed.logger = make_logger(
        cfg, run_dir, resume_step=state["env_steps"] if resume else None, saved=state["logger"]
    )
    if seed.logger is not None and not resume:
        seed.logger.log_hparams(run_config(cfg))
    seed.collectors = {
        "random": make_collector(c.env, None),
        "policy": make_collector(c.env, c.policy),
    }
    seed.iterators = {k: iter(v) for k, v in seed.collectors.items()}
    seed.started = time.perf_counter() - state["wall_s"]
    return seed


def _collect_episodes(
    active: list[_Seed], seeds: list[_Seed], group: SeedGroup, cfg: DictConfig, timers: dict
) -> None:
    """One real episode per active seed, stepped side by side; SAC updates once per real
    step, all seeds in one batched update (a seed whose episode has ended sits it out)."""
    algo = cfg.algo
    frames = {}
    for s in active:
        s.metrics = {}
        kind = "random" if s.episode < algo.warmup_episodes else "policy"
        s.c.env.set_seed(s.cfg.seed * 100_003 + s.episode)
        s.collectors[kind].reset()
        frames[id(s)] = s.iterators[kind]
    steps: dict[int, list] = {id(s): [] for s in active}
    updates = algo.updates_per_real_step
    going = {id(s) for s in active}
    while going:
        stepping = [s for s in active if id(s) in going]
        for s in stepping:
            with timers[id(s)]("collect"):
                frame = next(frames[id(s)]).reshape(-1)
                s.c.real_buffer.extend(frame.select(*REAL_KEYS))
                steps[id(s)].append(frame)
                if bool(frame["next", "done"].any()):
                    going.discard(id(s))
        learning = [
            s
            for s in stepping
            if updates
            and s.episode >= algo.warmup_episodes
            and len(s.c.real_buffer) >= algo.batch_size
        ]
        if learning:
            started = time.perf_counter()
            buffers = [s.c.real_buffer for s in seeds]
            ready = [s in learning for s in seeds]
            device = group.learner.log_alpha.device
            mask = None if all(ready) else torch.tensor(ready, device=device)
            for _ in range(updates):
                group.learner.update(_batch_per_seed(buffers, ready, algo.batch_size), active=mask)
            shared = time.perf_counter() - started
            for s in learning:
                timers[id(s)].seconds["collect"] += shared
    for s in active:
        s.episode_data = torch.cat(steps[id(s)])
        data = s.episode_data
        s.state["env_steps"] += data.shape[0]
        s.metrics.update(
            {"train/return": float(data["next", "reward"].sum()), "train/length": data.shape[0]}
        )
        progress = s.c.task.progress(data["next", "observation"])
        if progress is not None:
            s.metrics["train/progress_max"] = float(progress.max())
        s.metrics.update(_critic_on_real_episode(group.learner, s.c.slot, data, algo.sac.gamma))


def _batch_per_seed(
    buffers: list, ready: Sequence[bool], n: int, keys: Sequence = REAL_KEYS
) -> TensorDictBase:
    """``[K, n]``: a batch from each ready seed's buffer; a seed that sits the update out gets
    a batch borrowed from a ready one (same shapes; its update is masked out)."""
    lender = buffers[list(ready).index(True)]
    return torch.stack(
        [(b if r else lender).sample(n).select(*keys) for b, r in zip(buffers, ready, strict=True)]
    )


def _update_model(s: _Seed, cfg: DictConfig) -> bool:
    """Measure the model on the new episode, feed the ball; fit after the warm-up. Returns
    whether this was the first fit (its data already fed the ball)."""
    c = s.c
    obs, action, nxt = _transitions(s.episode_data)
    if c.sindy.is_fitted:
        s.metrics.update(_one_step_error(c.sindy, obs, action, nxt))
        if not _model_frozen(s, cfg):
            c.ball.update(_features(c, obs, action), c.sindy.predict(obs, action))
    first_fit = not c.sindy.is_fitted and s.episode + 1 >= cfg.algo.warmup_episodes
    if first_fit:
        all_obs, all_action, _ = _fit_on_all_real_data(c)
        c.ball.update(_features(c, all_obs, all_action), c.sindy.predict(all_obs, all_action))
        _write_equations(s, s.episode)
    return first_fit


def _model_frozen(s: _Seed, cfg: DictConfig) -> bool:
    """Whether SINDy and the ball stopped learning (``algo.freeze_model_after`` episodes)."""
    after = cfg.algo.get("freeze_model_after")
    return after is not None and s.episode >= after


def _imagine(
    group: SeedGroup, seeds: list[_Seed], cfg: DictConfig, n_steps: list[int]
) -> list[dict[str, float]]:
    """``n_steps[k]`` imagined steps of seed ``k``'s ``b`` envs, one SAC update after each;
    all seeds step as one ``[K, b]`` batch and a seed past its count sits the updates out.
    Which seeds update is decided on the host; the losses and the imagined rewards stay on
    the device until the end."""
    total = max(n_steps)
    out: list[dict[str, float]] = [{} for _ in seeds]
    if total == 0:
        return out
    device = group.learner.log_alpha.device
    k = len(seeds)
    task = seeds[0].c.task
    names = ["mean_reward", "done_fraction", "goal_fraction", "limit_fraction"]
    if task.progress_fn is not None:
        names += ["progress", "near_goal_fraction"]
    sums = torch.zeros(len(names), k, device=device)  # per metric, per seed; read once at the end
    masks: dict[tuple[bool, ...], torch.Tensor | None] = {}

    def mask_of(flags: tuple[bool, ...]) -> torch.Tensor | None:
        if flags not in masks:
            masks[flags] = None if all(flags) else torch.tensor(flags, device=device)
        return masks[flags]

    env, buffers = group.model_env, [s.c.imagined_buffer for s in seeds]
    # SINDy-SAC samples its own batch size; OSCAR with a buffer samples the imagined batch
    batch_size = cfg.algo.get("batch_size", cfg.algo.imagined_batch)
    stored = list(REAL_KEYS) + (["W", ("next", "W")] if cfg.algo.model_in_state else [])
    real = _RealRows(seeds, cfg) if cfg.algo.get("real_fraction", 0.0) else None
    td = env.reset()
    for step in range(total):
        stepping = tuple(n > step for n in n_steps)
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = group.imagine_policy(td)
        transition, td = env.step_and_maybe_reset(td)
        weight = mask_of(stepping)
        step_means = _imagined_step_means(task, transition, with_progress=len(names) > 4)
        sums += step_means if weight is None else step_means * weight
        if buffers[0] is None:  # OSCAR: the imagined batch is consumed directly
            batch = transition if real is None else real.mixed_into(transition, stepping)
            group.learner.update(batch, active=weight)
            continue
        # SINDy-SAC (and OSCAR with algo.imagined_buffer_size): store, then train from the
        # imagined buffers
        for slot, buffer in enumerate(buffers):
            if stepping[slot]:
                buffer.extend(transition[slot].select(*stored))
        ready = tuple(f and len(b) >= batch_size for f, b in zip(stepping, buffers, strict=True))
        if any(ready):
            batch = _batch_per_seed(buffers, ready, batch_size, stored)
            if real is not None:
                batch = real.mixed_into(batch, ready)
            group.learner.update(batch, active=mask_of(ready))
    counts = torch.tensor(n_steps, device=device).clamp_min(1)
    means = (sums / counts).tolist()
    for slot, n in enumerate(n_steps):
        if n:
            out[slot] = {f"imagined/{name}": m[slot] for name, m in zip(names, means, strict=True)}
            out[slot]["imagined/steps"] = float(n)
    return out


class _RealRows:
    """Real transitions for OSCAR's SAC updates (``algo.real_fraction``, a deviation from
    Algorithm 2, whose updates are imagined only): each real row carries the ball centre
    ``Ŵ`` as its model, the input the policy acts on in the real environment."""

    def __init__(self, seeds: list[_Seed], cfg: DictConfig) -> None:
        self.n = max(1, round(cfg.algo.real_fraction * cfg.algo.imagined_batch))
        self.buffers = [s.c.real_buffer for s in seeds]
        dtype = seeds[0].c.sampler.dtype
        self.centers = torch.stack([s.c.ball.center.to(dtype) for s in seeds])  # [K, p, d]

    def mixed_into(self, transition: TensorDictBase, stepping: tuple[bool, ...]) -> TensorDictBase:
        """``transition`` ``[K, b]`` with ``n`` real rows per seed appended (``stepping``: the
        seeds that update; the others borrow rows, their update is masked out)."""
        rows = _batch_per_seed(self.buffers, stepping, self.n)
        model = self.centers.unsqueeze(1).expand(-1, self.n, -1, -1).to(rows.device)
        rows.set("W", model)
        rows.set(("next", "W"), model)
        keys = ["observation", "W", "action", ("next", "observation"), ("next", "W")]
        keys += [("next", "reward"), ("next", "terminated")]
        imagined = transition.select(*keys)
        rows = rows.select(*keys).to(imagined.device)
        reward = ("next", "reward")
        rows.set(reward, rows.get(reward).to(imagined.get(reward).dtype))
        return torch.cat([imagined, rows], dim=1)  # [K, b + n]


def _imagined_step_means(
    task: Task, transition: TensorDictBase, with_progress: bool
) -> torch.Tensor:
    """Per seed, this imagined step's mean reward, done, goal and limit-exit fractions (and,
    where the task has a progress measure, the mean progress of the next states and the
    fraction at progress ≥ ``NEAR_GOAL``): ``[n_metrics, K]``, on the device."""
    nxt = transition["next", "observation"]
    columns = [
        transition["next", "reward"].float(),
        transition["next", "done"].float(),
        task.terminated(nxt).float(),
        task.out_of_limits(nxt).float(),
    ]
    if with_progress:
        progress = task.progress(nxt).float()
        columns += [progress, (progress >= NEAR_GOAL).float()]
    return torch.stack([c.flatten(1).mean(1) for c in columns])


@torch.no_grad()
def evaluate_policy(env: EnvBase, policy, cfg: DictConfig, episode: int) -> float:
    """Mean return of ``policy``'s mode over ``eval_episodes`` real episodes of ``env``, from
    start states that depend on the seed and the episode only (every algorithm sees the same)."""
    returns = []
    for k in range(cfg.algo.eval_episodes):
        env.set_seed(cfg.seed * 100_003 + 50_000 + episode * 97 + k)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.rollout(
                env.max_steps, policy, break_when_any_done=True, auto_cast_to_device=True
            )
        returns.append(float(td["next", "reward"].sum()))
    return float(np.mean(returns))


def _finish_episode(s: _Seed, cfg: DictConfig, timer: PhaseTimer) -> None:
    """Evaluate, log and write the results row of one seed's episode; set what its
    checkpoint will hold."""
    algo, episode, metrics = cfg.algo, s.episode, s.metrics
    data = s.episode_data
    episode_return = metrics["train/return"]
    eval_return = None
    if algo.eval_episodes and (episode + 1) % algo.eval_every == 0:
        with timer("eval"):
            eval_return = evaluate_policy(s.c.eval_env, s.c.policy, s.cfg, episode)
        metrics["eval/return"] = eval_return
    s.state["episode"] = episode + 1
    s.state["wall_s"] = time.perf_counter() - s.started
    metrics.update(timer.metrics())
    s.results.write(
        {
            "episode": episode + 1,
            "env_steps": s.state["env_steps"],
            "return": episode_return,
            "length": data.shape[0],
            "wall_s": round(s.state["wall_s"], 3),
            "eval_return": "" if eval_return is None else eval_return,
        }
    )
    if s.logger is not None:
        s.logger.log_metrics(metrics, step=s.state["env_steps"])
    s.summary.returns.append(episode_return)
    s.summary.last_metrics = metrics
    if not s.summary.first_losses:
        s.summary.first_losses = {k: v for k, v in metrics.items() if k.startswith("loss/")}
    reason = stop_reason(cfg, s.results, eval_return)
    s.summary.stop_reason = reason
    s.finished = reason is not None or s.state["episode"] == cfg.episodes
    s.state["finished"] = reason is not None
    s.state["stop_reason"] = reason
    s.state["logger"] = logger_state(s.logger)


def stop_reason(cfg: DictConfig, results: ResultsWriter, eval_return: float | None) -> str | None:
    """Why a seed stops after the episode ``results`` has just recorded, or ``None``:

    * ``"stop_at_return"``: its training or evaluation return reached ``stop_at_return``;
    * ``"held_goal"``: it has solved the task (a training or evaluation return reached the
      task's ``solved_return``) and its last ``stop_when_held`` training returns all reached
      ``held_return`` (default: ``solved_return``); ``run.json`` records it
      (:meth:`ResultsWriter.record_held_goal`), so the analysis can carry the run forward and
      mark it. Requiring the solve first keeps "episodes until solved" unbiased: a stopped
      seed can no longer solve.
    """
    best = max(results.returns[-1], -np.inf if eval_return is None else eval_return)
    if cfg.stop_at_return is not None and best >= cfg.stop_at_return:
        return "stop_at_return"
    hold, solved = cfg.get("stop_when_held"), results.metadata.solved_return
    bar = solved if cfg.get("held_return") is None else cfg.held_return
    has_solved = solved is not None and results.best_return >= solved
    if has_solved and held_for(results.returns, hold, bar):
        results.record_held_goal(hold, bar, budget=int(cfg.episodes))
        return "held_goal"
    return None


def _stop_still_on(cfg: DictConfig, saved_state: dict) -> bool:
    """Whether the rule that stopped a finished run still holds in ``cfg`` (a rerun without it
    continues the run); checkpoints from before ``stop_when_held`` were stopped at a return."""
    if saved_state.get("stop_reason", "stop_at_return") == "held_goal":
        return cfg.get("stop_when_held") is not None
    return cfg.stop_at_return is not None


def _close_seed(s: _Seed) -> None:
    if s.results is not None:
        s.results.close()
    for collector in s.collectors.values():
        collector.shutdown()
    close_logger(s.logger)


# ---------------------------------------------------------------------------- helpers
def discounted_returns(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """Monte-Carlo returns ``G_t = r_t + γ G_{t+1}`` of one episode, ``G_T = 0`` after its
    last step (a truncated episode is not bootstrapped)."""
    values = rewards.double().tolist()
    running = 0.0
    for t in range(len(values) - 1, -1, -1):
        running = values[t] + gamma * running
        values[t] = running
    return torch.tensor(values, dtype=torch.float64)


def _critic_on_real_episode(learner, slot: int, data: TensorDictBase, gamma: float) -> dict:
    """The critic on the states and actions of the episode just collected, against the
    discounted returns that followed them: ``critic/q_bias`` > 0 is overestimation (the
    start of divergence), at the episode's own policy and, for OSCAR, ``W = Ŵ``."""
    q = learner.q_values(slot, data).double()
    returns = discounted_returns(data["next", "reward"].reshape(-1).cpu(), float(gamma))
    returns = returns.to(q.device)
    return {
        "critic/q_real": float(q.mean()),
        "critic/mc_return": float(returns.mean()),
        "critic/q_bias": float((q - returns).mean()),
        "critic/q_start": float(q[0]),
        "critic/mc_return_start": float(returns[0]),
    }


def _n_imagined(cfg: DictConfig, episode_length: int) -> int:
    if cfg.algo.imagined_steps is not None:
        return int(cfg.algo.imagined_steps)
    return max(1, round(cfg.algo.imagined_steps_per_real_step * episode_length))


def _transitions(data: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return data["observation"], data["action"], data["next", "observation"]


def _fit_on_all_real_data(c: Components) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Fit SINDy on every real transition so far; return them."""
    obs, action, nxt = _transitions(c.real_buffer[:])
    c.sindy.fit(obs, action, nxt)
    return obs, action, nxt


def _features(c: Components, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    return c.library(torch.cat([obs, action], -1).double())


def _one_step_error(sindy, obs, action, nxt) -> dict[str, float]:
    """One-step MSE of the model on data it was not fitted on, against ``next = current``."""
    with torch.no_grad():
        mse = (sindy.predict(obs.double(), action.double()) - nxt.double()).pow(2).mean()
    persistence = (obs.double() - nxt.double()).pow(2).mean()
    return {
        "model/one_step_mse": float(mse),
        "model/persistence_mse": float(persistence),
        "model/one_step_error_ratio": float(mse / persistence.clamp_min(1e-30)),
    }


def _model_metrics(c: Components) -> dict[str, float]:
    return {
        "model/active_terms": float(c.sindy.n_active_terms),
        "ball/logdet_shape": c.ball.shape_logdet(),
        "ball/trace_shape": c.ball.shape_trace(),
        "ball/count": float(c.ball.count),
    }


def _keep_equations_up_to(run_dir: Path, episode: int | None) -> None:
    """On resume, drop the ``equations.txt`` blocks written after the checkpoint (their
    episodes are about to be redone); a fresh run starts the file empty."""
    path = run_dir / "equations.txt"
    if episode is None or not path.is_file():
        path.unlink(missing_ok=True)
        return
    blocks = [b for b in path.read_text().split("\n\n") if b.strip()]
    kept = [b for b in blocks if int(b.split(",", 1)[0].removeprefix("# episode ")) <= episode]
    write_text_atomically(path, "".join(b + "\n\n" for b in kept))


def _write_equations(s: _Seed, episode: int) -> None:
    c, logger, env_steps = s.c, s.logger, s.state["env_steps"]
    names = list(c.task.observation_names) + [f"a{i}" for i in range(c.task.action_dim)]
    c.sindy.input_names = names
    lines = c.sindy.equations(precision=4)
    with (s.run_dir / "equations.txt").open("a") as f:
        f.write(f"# episode {episode + 1}, env steps {env_steps}, fit {int(c.sindy.n_fits)}\n")
        f.write("\n".join(lines) + "\n\n")
    if is_wandb(logger):
        import wandb

        table = wandb.Table(columns=["episode", "state", "equation"])
        for name, line in zip(c.task.observation_names, lines, strict=True):
            table.add_data(episode + 1, name, line)
        logger.log_metrics({"model/equations": table}, step=env_steps)


def run_metadata(
    cfg: DictConfig, task: Task, run_dir: Path, *, resumed_after: int | None
) -> RunMetadata:
    """What ``run.json`` records; a resume appends ``{after_episode, commit}`` to the run's."""
    commit = git_commit()
    if resumed_after is not None and (run_dir / METADATA_FILE).is_file():
        metadata = read_metadata(run_dir)
        metadata.resumes.append({"after_episode": resumed_after, "commit": commit})
        metadata.held_goal = None  # the run goes on; a later stop records itself again
        return metadata
    samples_models = model_kind(cfg) == "ensemble"  # only then is λ part of what the run is
    noise = OmegaConf.select(cfg, "env.noise") or {}
    train_ratio = OmegaConf.select(cfg, "algo.train_ratio")
    return RunMetadata(
        env=task.name,
        algo=cfg.algo.name,
        seed=int(cfg.seed),
        ball_scale=float(cfg.algo.ball.scale) if samples_models else None,
        commit=commit,
        solved_return=task.solved_return,
        noise_family=str(noise.get("family", "none")),
        noise_scale=float(noise.get("scale", 0.0)),
        train_ratio=None if train_ratio is None else float(train_ratio),
        precision=str(cfg.get("precision", "fp32")),
    )


def close_logger(logger) -> None:
    """Flush and close the logger's backend (W&B writes its offline run at ``finish``)."""
    experiment = getattr(logger, "experiment", None)
    for method in ("finish", "close"):
        if callable(getattr(experiment, method, None)):
            getattr(experiment, method)()
            return
