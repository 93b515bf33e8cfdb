"""The Dyna loop of OSCAR (Algorithm 2), SINDy-SAC and SAC — one function, top to bottom.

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
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.checkpoint import StopOnSignal
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from torchrl_oscar.results import (
    METADATA_FILE,
    ResultsWriter,
    RunMetadata,
    git_commit,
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
from torchrl_oscar.training.config import ConfigError, model_kind, validate
from torchrl_oscar.training.factories import (
    REAL_KEYS,
    Components,
    make_collector,
    make_components,
)
from torchrl_oscar.training.loggers import is_wandb, logger_state, make_logger

__all__ = ["RunSummary", "run"]

warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torchrl(\.|$)")


@dataclass
class RunSummary:
    """What :func:`run` returns: where things are and the per-episode numbers."""

    run_dir: Path
    returns: list[float] = field(default_factory=list)
    first_losses: dict[str, float] = field(default_factory=dict)
    last_metrics: dict[str, float] = field(default_factory=dict)
    #: the signal (``"SIGTERM"``, ``"SIGINT"``) that stopped the run early, if any
    stopped_by: str | None = None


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


def run(cfg: DictConfig) -> RunSummary:
    """Train the run a composed config describes (see :func:`torchrl_oscar.training.compose`).

    A SIGTERM or SIGINT (e.g. a Slurm pre-emption) lets the current episode finish, writes a
    checkpoint and returns with :attr:`RunSummary.stopped_by` set; ``resume=<run_dir>``
    continues the run from there.
    """
    validate(cfg)
    run_dir = Path(str(cfg.run_dir))
    resume = resume_requested(cfg.resume, run_dir)
    if resume:
        check_same_run(run_dir / "config.yaml", cfg)
        saved_state = RunCheckpoint.saved_run_state(run_dir)
        if saved_state["episode"] >= cfg.episodes:  # a sweep rerun over finished jobs
            print(
                f"{run_dir}: all {saved_state['episode']} episodes done (episodes={cfg.episodes})"
            )
            return RunSummary(run_dir=run_dir)
    elif latest_checkpoint(run_dir) is not None:
        raise ConfigError(
            f"run_dir={str(run_dir)!r} already holds a run's checkpoint: continue it with "
            f"resume={run_dir} (or resume=auto), or choose another run_dir"
        )
    torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    task = get_task(cfg.env.name)
    c = make_components(cfg, task)
    algo = cfg.algo
    model_based = model_kind(cfg) != "none"

    state: dict = {
        "episode": 0,
        "env_steps": 0,
        "wall_s": 0.0,
        "sindy_input_names": None,
        "logger": {},
    }
    checkpoint = RunCheckpoint(run_dir, c, state, every=cfg.checkpoint_every)
    resumed_after = None
    if resume:
        # tensors load onto the devices they were saved from and are copied into the live
        # objects (a resume may change `device`); the RNG states are drawn again below
        checkpoint.restore()
        resumed_after = state["episode"]
        if c.sindy is not None:
            c.sindy.input_names = state["sindy_input_names"]
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(run_config(cfg), run_dir / ("config_resumed.yaml" if resume else "config.yaml"))
    results = ResultsWriter(
        run_dir,
        _metadata(cfg, task, run_dir, resumed_after=resumed_after),
        resume_after=resumed_after,
    )
    _keep_equations_up_to(run_dir, resumed_after)
    logger = make_logger(
        cfg, run_dir, resume_step=state["env_steps"] if resume else None, saved=state["logger"]
    )
    if logger is not None and not resume:
        logger.log_hparams(run_config(cfg))
    collectors = {"random": make_collector(c.env, None), "policy": make_collector(c.env, c.policy)}
    iterators = {k: iter(v) for k, v in collectors.items()}
    summary = RunSummary(run_dir=run_dir)
    started = time.perf_counter() - state["wall_s"]
    if resume:  # last, so the continuation draws exactly what the original would
        checkpoint.restore_rng()

    bar = tqdm(
        range(state["episode"], cfg.episodes),
        initial=state["episode"],
        total=cfg.episodes,
        disable=not cfg.progress,
        desc=f"{task.name}/{algo.name}",
    )
    with StopOnSignal() as stop:
        for episode in bar:
            timer = PhaseTimer()
            metrics: dict[str, float] = {}
            warmup = episode < algo.warmup_episodes

            # 1. one real episode (SAC also learns here, once per real step)
            with timer("collect"):
                kind = "random" if warmup else "policy"
                c.env.set_seed(cfg.seed * 100_003 + episode)
                collectors[kind].reset()
                episode_data, sac_metrics = _collect_episode(iterators[kind], c, cfg, warmup)
            metrics.update(sac_metrics)
            episode_return = float(episode_data["next", "reward"].sum())
            state["env_steps"] += episode_data.shape[0]
            metrics.update({"train/return": episode_return, "train/length": episode_data.shape[0]})

            if model_based:
                # 2. the model on held-out data, the ball (Algorithm 2, lines 3–7 and 12–13)
                with timer("model"):
                    obs, action, nxt = _transitions(episode_data)
                    if c.sindy.is_fitted:
                        metrics.update(_one_step_error(c.sindy, obs, action, nxt))
                        c.ball.update(_features(c, obs, action), c.sindy.predict(obs, action))
                    first_fit = not c.sindy.is_fitted and episode + 1 >= algo.warmup_episodes
                    if first_fit:
                        all_obs, all_action, _ = _fit_on_all_real_data(c)
                        c.ball.update(
                            _features(c, all_obs, all_action), c.sindy.predict(all_obs, all_action)
                        )
                        _write_equations(run_dir, episode, c, logger, state["env_steps"])
                # 3. imagination with SAC updates (lines 17–31)
                if c.sindy.is_fitted:
                    with timer("imagine"):
                        metrics.update(_imagine(c, cfg, _n_imagined(cfg, episode_data.shape[0])))
                    # 4. refit on all real data (line 32)
                    if not first_fit:
                        with timer("refit"):
                            _fit_on_all_real_data(c)
                            _write_equations(run_dir, episode, c, logger, state["env_steps"])
                    metrics.update(_model_metrics(c))

            # 5. evaluation, logging, results, checkpoint
            eval_return = None
            if algo.eval_episodes and (episode + 1) % algo.eval_every == 0:
                with timer("eval"):
                    eval_return = _evaluate(c, cfg, episode)
                metrics["eval/return"] = eval_return
            state["episode"] = episode + 1
            state["wall_s"] = time.perf_counter() - started
            metrics.update(timer.metrics())
            results.write(
                {
                    "episode": episode + 1,
                    "env_steps": state["env_steps"],
                    "return": episode_return,
                    "length": episode_data.shape[0],
                    "wall_s": round(state["wall_s"], 3),
                    "eval_return": "" if eval_return is None else eval_return,
                }
            )
            if logger is not None:
                logger.log_metrics(metrics, step=state["env_steps"])
            summary.returns.append(episode_return)
            summary.last_metrics = metrics
            if not summary.first_losses:
                summary.first_losses = {k: v for k, v in metrics.items() if k.startswith("loss/")}
            bar.set_postfix(ret=f"{episode_return:.1f}", steps=state["env_steps"])
            best = max(episode_return, -np.inf if eval_return is None else eval_return)
            solved = cfg.stop_at_return is not None and best >= cfg.stop_at_return
            last = solved or state["episode"] == cfg.episodes or stop.requested
            if c.sindy is not None:
                state["sindy_input_names"] = c.sindy.input_names
            state["logger"] = logger_state(logger)
            with timer("checkpoint"):
                checkpoint.save(state["episode"], force=last)
            if solved or stop.requested:
                summary.stopped_by = stop.signal_name
                break
    bar.close()
    results.close()
    for collector in collectors.values():
        collector.shutdown()
    _close(logger)
    return summary


# ----------------------------------------------------------------------------- phases
def _collect_episode(
    frames: Iterator[TensorDictBase], c: Components, cfg: DictConfig, warmup: bool
) -> tuple[TensorDictBase, dict[str, float]]:
    """Step the collector until the episode ends; SAC updates once per real step."""
    steps, losses = [], defaultdict(list)
    updates = 0 if warmup else cfg.algo.updates_per_real_step
    while True:
        frame = next(frames).reshape(-1)
        c.real_buffer.extend(frame.select(*REAL_KEYS))
        steps.append(frame)
        if updates and len(c.real_buffer) >= cfg.algo.batch_size:
            for _ in range(updates):
                for k, v in c.learner.update(c.real_buffer.sample(cfg.algo.batch_size)).items():
                    losses[k].append(v)
        if bool(frame["next", "done"].any()):
            break
    return torch.cat(steps), {k: float(np.mean(v)) for k, v in losses.items()}


def _imagine(c: Components, cfg: DictConfig, n_steps: int) -> dict[str, float]:
    """``n_steps`` imagined steps of ``b`` envs, one SAC update after each."""
    if n_steps == 0:
        return {}
    losses = defaultdict(list)
    rewards, dones = [], []
    td = c.model_env.reset()
    for _ in range(n_steps):
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = c.policy(td)
        transition, td = c.model_env.step_and_maybe_reset(td)
        rewards.append(transition["next", "reward"].mean())
        dones.append(transition["next", "done"].float().mean())
        if c.imagined_buffer is None:  # OSCAR: the imagined batch is consumed directly
            batch = transition
        else:  # SINDy-SAC: store, then train from the imagined buffer
            c.imagined_buffer.extend(transition.select(*REAL_KEYS))
            if len(c.imagined_buffer) < cfg.algo.batch_size:
                continue
            batch = c.imagined_buffer.sample(cfg.algo.batch_size)
        for k, v in c.learner.update(batch).items():
            losses[k].append(v)
    out = {k: float(np.mean(v)) for k, v in losses.items()}
    out["imagined/mean_reward"] = float(torch.stack(rewards).mean())
    out["imagined/done_fraction"] = float(torch.stack(dones).mean())
    out["imagined/steps"] = float(n_steps)
    return out


@torch.no_grad()
def _evaluate(c: Components, cfg: DictConfig, episode: int) -> float:
    """Mean return of the deterministic policy over ``eval_episodes`` real episodes."""
    returns = []
    for k in range(cfg.algo.eval_episodes):
        c.eval_env.set_seed(cfg.seed * 100_003 + 50_000 + episode * 97 + k)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            td = c.eval_env.rollout(
                c.eval_env.max_steps, c.policy, break_when_any_done=True, auto_cast_to_device=True
            )
        returns.append(float(td["next", "reward"].sum()))
    return float(np.mean(returns))


# ---------------------------------------------------------------------------- helpers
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


def _write_equations(run_dir: Path, episode: int, c: Components, logger, env_steps: int) -> None:
    names = list(c.task.observation_names) + [f"a{i}" for i in range(c.task.action_dim)]
    c.sindy.input_names = names
    lines = c.sindy.equations(precision=4)
    with (run_dir / "equations.txt").open("a") as f:
        f.write(f"# episode {episode + 1}, env steps {env_steps}, fit {int(c.sindy.n_fits)}\n")
        f.write("\n".join(lines) + "\n\n")
    if is_wandb(logger):
        import wandb

        table = wandb.Table(columns=["episode", "state", "equation"])
        for name, line in zip(c.task.observation_names, lines, strict=True):
            table.add_data(episode + 1, name, line)
        logger.log_metrics({"model/equations": table}, step=env_steps)


def _metadata(
    cfg: DictConfig, task: Task, run_dir: Path, *, resumed_after: int | None
) -> RunMetadata:
    """What ``run.json`` records; a resume appends ``{after_episode, commit}`` to the run's."""
    commit = git_commit()
    if resumed_after is not None and (run_dir / METADATA_FILE).is_file():
        metadata = read_metadata(run_dir)
        metadata.resumes.append({"after_episode": resumed_after, "commit": commit})
        return metadata
    samples_models = model_kind(cfg) == "ensemble"  # only then is λ part of what the run is
    return RunMetadata(
        env=task.name,
        algo=cfg.algo.name,
        seed=int(cfg.seed),
        ball_scale=float(cfg.algo.ball.scale) if samples_models else None,
        commit=commit,
        solved_return=task.solved_return,
    )


def _close(logger) -> None:
    """Flush and close the logger's backend (W&B writes its offline run at ``finish``)."""
    experiment = getattr(logger, "experiment", None)
    for method in ("finish", "close"):
        if callable(getattr(experiment, method, None)):
            getattr(experiment, method)()
            return
