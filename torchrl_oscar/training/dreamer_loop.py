"""The DreamerV3 baseline's loop (``algo=dreamerv3``) — one function, top to bottom.

It writes what the Dyna loop writes (``results.csv``, ``run.json``, ``config.yaml``,
checkpoints, the logger's run), so ``oscar-plot``, ``resume`` and the sweeps treat it like the
other algorithms. A list of seeds (``seed=[0,1,2]``) trains them one after another in this
process, each into ``run_dir/seed<k>/``.

Per real episode:

1. collect one real episode (uniform random actions for ``algo.warmup_episodes``, then the
   agent's acting policy, which filters its latent state step by step) into the sequence
   replay;
2. ``train_ratio`` replayed steps per real step: the :class:`~torchrl.trainers.algorithms.
   DreamerV3UpdateRatio` schedule owes ``steps · train_ratio / (batch_size · batch_length)``
   updates since the first step, each on ``batch_size`` sequences of ``batch_length`` steps
   (the reference trains between environment steps; here the owed updates run after each
   episode, as the Dyna loop's do);
3. evaluate (the policy's mode), log, write the results row and the checkpoint.
"""

from __future__ import annotations

import contextlib
from functools import partial
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.checkpoint import StopOnSignal
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.trainers.algorithms import DreamerV3UpdateRatio
from tqdm.auto import tqdm

from torchrl_oscar.agents.dreamer import (
    REPLAY_KEYS,
    DreamerV3Settings,
    make_dreamer_v3,
)
from torchrl_oscar.tasks import Task
from torchrl_oscar.training.checkpointing import RunCheckpoint
from torchrl_oscar.training.config import seed_configs, validate
from torchrl_oscar.training.evaluation import evaluate_policy
from torchrl_oscar.training.run_record import (
    Resume,
    RunSummary,
    SeedRecord,
    open_run_folders,
    resume_state,
)
from torchrl_oscar.training.systems import make_real_envs, make_task

__all__ = ["run_dreamer"]


def run_dreamer(cfg: DictConfig) -> RunSummary | list[RunSummary]:
    """Train DreamerV3 as ``cfg`` says (``algo=dreamerv3``); one :class:`RunSummary` per seed.

    A SIGTERM or SIGINT lets the current episode finish, writes a checkpoint and returns with
    :attr:`RunSummary.stopped_by` set; ``resume=<run_dir>`` continues from there. The run
    folders are locked for the run (:func:`~torchrl_oscar.training.run_record.open_run_folders`):
    a second process training into them is refused. An exception closes the seed's files, envs
    and logger run, and leaves its finished rows and last checkpoint as they were.
    """
    validate(cfg)
    with open_dict(cfg):
        cfg.run_dir = str(cfg.run_dir)  # resolve ${now} once for every seed
    torch.set_num_threads(int(cfg.threads))
    summaries = []
    with open_run_folders(cfg), StopOnSignal() as stop:
        for one in seed_configs(cfg):
            summaries.append(_run_seed(one, make_task(cfg), stop))
            if summaries[-1].stopped_by is not None:
                break
    return summaries if not isinstance(cfg.seed, int) else summaries[0]


def _run_seed(cfg: DictConfig, task: Task, stop: StopOnSignal) -> RunSummary:
    run_dir = Path(str(cfg.run_dir))
    summary = RunSummary(run_dir=run_dir)
    resume = resume_state(cfg)
    if resume == "done":
        return summary
    with contextlib.ExitStack() as stack:
        _train_seed(cfg, task, stop, resume, summary, stack)
    return summary


def _train_seed(
    cfg: DictConfig,
    task: Task,
    stop: StopOnSignal,
    resume: Resume | None,
    summary: RunSummary,
    stack: contextlib.ExitStack,
) -> None:
    """One seed's training into ``summary``; what it opens (its envs, its record, the bar) is
    closed by ``stack``, however it ends."""
    algo = cfg.algo
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    settings = DreamerV3Settings(**OmegaConf.to_container(algo.dreamer, resolve=True))
    agent = make_dreamer_v3(task.obs_dim, task.action_dim, settings)
    env, eval_env = make_real_envs(cfg)
    stack.callback(env.close)
    stack.callback(eval_env.close)
    for one in (env, eval_env):
        one.append_transform(agent.env_transforms())
    replay = agent.replay_buffer(algo.real_buffer_size, algo.batch_size, algo.batch_length)
    schedule = DreamerV3UpdateRatio(algo.train_ratio / (algo.batch_size * algo.batch_length))
    schedule.reset(0)  # updates are owed for every real step, the warm-up's included
    checkpoint = partial(
        RunCheckpoint.of_parts,
        parts={"agent": agent, "update_ratio": schedule},
        buffers={"replay": replay},
        envs=(env, eval_env),
        every=cfg.checkpoint_every,
    )
    record = stack.enter_context(
        SeedRecord(cfg, task, checkpoint, resume, summary, counters={"updates": 0})
    )
    if resume:
        record.checkpoint.restore_rng()
    state = record.state
    bar = tqdm(
        range(state["episode"], cfg.episodes),
        initial=state["episode"],
        total=cfg.episodes,
        disable=not cfg.progress,
        desc=f"{task.name}/dreamerv3 seed {cfg.seed}",
    )
    stack.callback(bar.close)
    for episode in bar:
        metrics: dict[str, float] = {}
        # 1. one real episode into the replay
        random_actions = episode < algo.warmup_episodes
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            data = env.rollout(
                env.max_steps,
                None if random_actions else agent.policy,
                break_when_any_done=True,
                auto_cast_to_device=True,
            )
        replay.extend(data.select(*REPLAY_KEYS))
        state["env_steps"] += data.shape[0]
        episode_return = float(data["next", "reward"].sum())
        metrics.update({"train/return": episode_return, "train/length": data.shape[0]})
        # 2. the owed updates, once the warm-up has filled the replay
        if not random_actions or episode + 1 == algo.warmup_episodes:
            sums: dict[str, torch.Tensor] = {}  # summed on the device, read once
            n = schedule(state["env_steps"])
            for _ in range(n):
                sequences = replay.sample().reshape(algo.batch_size, algo.batch_length)
                for key, value in agent.update(sequences).items():
                    sums[key] = sums[key] + value if key in sums else value
            state["updates"] += n
            for key, total in sums.items():  # loss_model_reco -> loss/model_reco; others
                name = key.removeprefix("loss_")  # (return_scale, actor_entropy, ...)
                metrics[f"loss/{name}" if name != key else f"dreamer/{key}"] = float(total) / n
        metrics["loss/updates"] = float(state["updates"])
        # 3. evaluation, logging, results, checkpoint
        eval_return = None
        if algo.eval_episodes and (episode + 1) % algo.eval_every == 0:
            eval_return = evaluate_policy(eval_env, agent.policy, cfg, episode)
            metrics["eval/return"] = eval_return
        record.finish_episode(data.shape[0], metrics, eval_return)
        stopping = stop.requested
        record.checkpoint.save(state["episode"], force=record.finished or stopping)
        bar.set_postfix(ret=f"{episode_return:.1f}", updates=state["updates"])
        if stopping:
            summary.stopped_by = stop.signal_name
            break
        if state["finished"]:  # stopped early (stop_at_return, stop_when_held)
            break
