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
import subprocess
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
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from torchrl_oscar.tasks import get_task
from torchrl_oscar.training.config import ConfigError, validate
from torchrl_oscar.training.factories import (
    REAL_KEYS,
    Components,
    make_collector,
    make_components,
    make_logger,
)
from torchrl_oscar.training.records import (
    ResultsWriter,
    load_checkpoint,
    recover_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)

__all__ = ["RunSummary", "run"]

warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torchrl(\.|$)")


@dataclass
class RunSummary:
    """What :func:`run` returns: where things are and the per-episode numbers."""

    run_dir: Path
    returns: list[float] = field(default_factory=list)
    first_losses: dict[str, float] = field(default_factory=dict)
    last_metrics: dict[str, float] = field(default_factory=dict)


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
    """Train the run a composed config describes (see :func:`torchrl_oscar.training.compose`)."""
    validate(cfg)
    run_dir = Path(str(cfg.run_dir))
    resume = _resuming(cfg.resume, run_dir)
    torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    task = get_task(cfg.env.name)
    c = make_components(cfg, task)
    algo = cfg.algo
    model_based = algo.model != "none"

    state = {"episode": 0, "env_steps": 0, "wall_s": 0.0}
    saved = None
    if resume:
        _check_same_run(run_dir / "config.yaml", cfg)
        saved = load_checkpoint(
            run_dir / "checkpoint", {"real": c.real_buffer, "imagined": c.imagined_buffer}
        )
        _restore(c, saved)
        state.update(saved["counters"])
        if state["episode"] >= cfg.episodes:  # a sweep rerun over finished jobs: leave them be
            print(f"{run_dir}: all {state['episode']} episodes done (episodes={cfg.episodes})")
            return RunSummary(run_dir=run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(
        _without_hydra(cfg), run_dir / ("config_resumed.yaml" if resume else "config.yaml")
    )
    metadata = _metadata(cfg)
    results = ResultsWriter(run_dir / "results.csv", metadata, resume=resume)
    if resume:
        results.truncate_after(state["episode"])
        results.note(f"resumed after episode {state['episode']}", f"commit {metadata['commit']}")
    logger = make_logger(cfg, run_dir)
    if logger is not None and not resume:
        logger.log_hparams(_without_hydra(cfg))
    collectors = {"random": make_collector(c.env, None), "policy": make_collector(c.env, c.policy)}
    iterators = {k: iter(v) for k, v in collectors.items()}
    summary = RunSummary(run_dir=run_dir)
    started = time.perf_counter() - state["wall_s"]
    if saved is not None:  # last, so the continuation draws exactly what the original would
        set_rng_state(saved["rng"])

    bar = tqdm(
        range(state["episode"], cfg.episodes),
        initial=state["episode"],
        total=cfg.episodes,
        disable=not cfg.progress,
        desc=f"{task.name}/{algo.name}",
    )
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
        last = solved or state["episode"] == cfg.episodes
        if state["episode"] % cfg.checkpoint_every == 0 or last:
            with timer("checkpoint"):
                _checkpoint(run_dir, c, state)
        if solved:
            break
    bar.close()
    results.close()
    for collector in collectors.values():
        collector.shutdown()
    _close(logger)
    _plot_returns(run_dir)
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


def _write_equations(run_dir: Path, episode: int, c: Components, logger, env_steps: int) -> None:
    names = list(c.task.observation_names) + [f"a{i}" for i in range(c.task.action_dim)]
    c.sindy.input_names = names
    lines = c.sindy.equations(precision=4)
    with (run_dir / "equations.txt").open("a") as f:
        f.write(f"# episode {episode + 1}, env steps {env_steps}, fit {int(c.sindy.n_fits)}\n")
        f.write("\n".join(lines) + "\n\n")
    experiment = getattr(logger, "experiment", None)
    if logger is not None and type(logger).__name__ == "WandbLogger" and experiment is not None:
        import wandb

        table = wandb.Table(columns=["episode", "state", "equation"])
        for name, line in zip(c.task.observation_names, lines, strict=True):
            table.add_data(episode + 1, name, line)
        experiment.log({"model/equations": table}, step=env_steps)


def _checkpoint(run_dir: Path, c: Components, counters: dict) -> None:
    state = {
        "counters": dict(counters),
        "learner": c.learner.state_dict(),
        "rng": rng_state(),
        "sindy": None if c.sindy is None else c.sindy.state_dict(),
        "sindy_input_names": None if c.sindy is None else c.sindy.input_names,
        "ball": None if c.ball is None else c.ball.state_dict(),
        "sampler_generator": None if c.sampler is None else c.sampler.generator.get_state(),
    }
    save_checkpoint(
        run_dir / "checkpoint", state, {"real": c.real_buffer, "imagined": c.imagined_buffer}
    )


def _restore(c: Components, saved: dict) -> None:
    c.learner.load_state_dict(saved["learner"])
    if c.sindy is not None:
        c.sindy.load_state_dict(saved["sindy"])
        c.sindy.input_names = saved["sindy_input_names"]
        c.ball.load_state_dict(saved["ball"])
        c.sampler.generator.set_state(saved["sampler_generator"])


def _without_hydra(cfg: DictConfig) -> DictConfig:
    """The resolved run config without Hydra's own node (resolved on ``cfg`` itself, so
    ``${now:}`` in ``run_dir`` keeps the value this run uses)."""
    resolved = {}
    for key in cfg:
        if key == "hydra":
            continue
        node = cfg[key]
        resolved[key] = (
            OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
        )
    return OmegaConf.create(resolved)


def _resuming(resume: str | None, run_dir: Path) -> bool:
    """Whether to continue from ``run_dir/checkpoint`` (``validate`` checked a named one).

    ``resume=auto`` continues only where a checkpoint exists: a sweep with fixed job folders
    (``conf/experiment``) rerun with the same command picks up every job where it stopped.
    """
    if resume is None:
        return False
    recover_checkpoint(run_dir / "checkpoint")
    if str(resume) == "auto":
        found = (run_dir / "checkpoint" / "state.pt").is_file()
        if not found and (run_dir / "results.csv").is_file():
            warnings.warn(
                f"resume=auto: {run_dir} has results.csv but no checkpoint; starting it afresh",
                stacklevel=2,
            )
        return found
    return True


# What a resumed run may change: its length, where and how it reports, and its speed knobs.
RESUMABLE_CHANGES = (
    "episodes",
    "resume",
    "run_dir",
    "progress",
    "checkpoint_every",
    "threads",
    "device",
    "logger",
    "stop_at_return",
)


def _flatten(node: object, prefix: str = "") -> dict[str, object]:
    if isinstance(node, dict):
        out: dict[str, object] = {}
        for key, value in node.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


def _check_same_run(saved_config: Path, cfg: DictConfig) -> None:
    """Refuse to continue a run under different settings (its results would mix two runs)."""
    if not saved_config.is_file():
        return  # a run from before config.yaml was written: nothing to compare
    before = _flatten(OmegaConf.to_container(OmegaConf.load(saved_config)))
    now = _flatten(OmegaConf.to_container(_without_hydra(cfg)))
    changed = [
        f"{key}: {before.get(key, '<absent>')!r} -> {now.get(key, '<absent>')!r}"
        for key in sorted(set(before) | set(now))
        if before.get(key) != now.get(key) and key.split(".")[0] not in RESUMABLE_CHANGES
    ]
    if changed:
        raise ConfigError(
            f"resume: {saved_config.parent} was trained with other settings ({'; '.join(changed)});"
            f" a resumed run may change only {', '.join(RESUMABLE_CHANGES)}"
        )


def _metadata(cfg: DictConfig) -> dict[str, object]:
    try:  # "-dirty": the run's code differs from the commit (uncommitted tracked changes)
        commit = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=7", "--exclude=*"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            check=False,
        ).stdout.strip()
    except OSError:
        commit = ""
    return {
        "env": cfg.env.name,
        "algo": cfg.algo.name,
        "ball_scale": OmegaConf.select(cfg, "algo.ball.scale", default=""),
        "seed": cfg.seed,
        "commit": commit or "unknown",
    }


def _close(logger) -> None:
    """Flush and close the logger's backend (W&B writes its offline run at ``finish``)."""
    experiment = getattr(logger, "experiment", None)
    for method in ("finish", "close"):
        if callable(getattr(experiment, method, None)):
            getattr(experiment, method)()
            return


def _plot_returns(run_dir: Path) -> None:
    from torchrl_oscar.plotting import plot_run

    plot_run(run_dir / "results.csv", run_dir / "returns.png")
