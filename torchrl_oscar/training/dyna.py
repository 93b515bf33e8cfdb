"""The Dyna loop of OSCAR (Algorithm 2), SINDy-SAC and SAC — one function, top to bottom.

Per real episode, for K >= 1 seeds of one config side by side (``seed=[0,1,2]``):

1. collect one real episode per seed (:class:`~torchrl_oscar.training.collect.RealEpisodes`:
   random actions for the warm-up, then the policy on ``s ‖ Ŵ``); SAC learns here, once per
   real step;
2. the model learner (:class:`~torchrl_oscar.modules.SINDyBallLearner`) measures its model on
   the new episode and feeds the ball with the model's predictions; after the warm-up it fits
   SINDy on all real data (Algorithm 2, lines 3–7 and 12–13);
3. imagination (:class:`~torchrl_oscar.envs.Imagination`): ``N_m`` imagined batches, one
   learner update each (lines 17–31);
4. the model learner refits on all real data (line 32);
5. evaluate, then record: results row, logs, checkpoint (:class:`SeedRecord`).

Which variant runs is data: ``algo.model`` (ensemble: sampled models; center: Ŵ; none), ``algo.
model_in_state`` (the networks on ``s ‖ W``), ``algo.imagined_buffer_size`` (consume imagined
batches or replay them), ``algo.updates_per_real_step`` (model-free), ``algo.loss`` (the learner).
"""

from __future__ import annotations

import contextlib
import time
import warnings
from functools import partial
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.checkpoint import StopOnSignal
from tqdm.auto import tqdm

from torchrl_oscar.envs import Imagination, RealRows
from torchrl_oscar.tasks import Task
from torchrl_oscar.training.checkpointing import RunCheckpoint
from torchrl_oscar.training.collect import RealEpisodes
from torchrl_oscar.training.config import seed_configs, validate
from torchrl_oscar.training.diagnostics import (
    PhaseTimer,
    critic_on_real_episode,
    real_episode_metrics,
)
from torchrl_oscar.training.evaluation import evaluate_policy
from torchrl_oscar.training.factories import SeedGroup, make_seed_group
from torchrl_oscar.training.run_record import (
    Resume,
    RunSummary,
    SeedRecord,
    open_run_folders,
    resume_state,
)
from torchrl_oscar.training.systems import make_task

__all__ = ["RunSummary", "run"]

warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torchrl(\.|$)")


def run(cfg: DictConfig) -> RunSummary | list[RunSummary]:
    """Train the run a composed config describes (see :func:`torchrl_oscar.training.compose`).

    ``seed=3`` trains one seed in ``run_dir``; ``seed=[0,1,2]`` trains K seeds in this one
    process, each writing ``run_dir/seed<k>/`` exactly as a single-seed run writes its folder
    (with the stacked SAC learner, their updates are one batched step). Returns the run's
    :class:`RunSummary` (a list of them for a list of seeds).

    A SIGTERM or SIGINT (e.g. a Slurm pre-emption) lets the current episode finish, writes a
    checkpoint and returns with :attr:`RunSummary.stopped_by` set; ``resume=<run_dir>``
    continues the run from there. The run folders are locked while the run trains
    (:func:`~torchrl_oscar.training.run_record.open_run_folders`); an exception closes every
    seed's files, collectors and logger run, and leaves the finished rows and the last
    checkpoints as they were.
    """
    validate(cfg)
    with open_dict(cfg):
        cfg.run_dir = str(cfg.run_dir)  # resolve ${now} once for every seed
    cfgs = seed_configs(cfg)
    summaries = [RunSummary(run_dir=Path(str(one.run_dir))) for one in cfgs]
    torch.set_num_threads(int(cfg.threads))
    task = make_task(cfg)
    with open_run_folders(cfg), StopOnSignal() as stop:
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
    resumes: list[Resume | None],
    summaries: list[RunSummary],
    stop: StopOnSignal,
) -> bool:
    """Train these seeds (none of them done) side by side until each has finished, a signal
    came, or some seed stopped early while others go on: then ``True``, every seed
    checkpointed, so that :func:`run` rebuilds the batch without the stopped ones (a smaller
    stack costs less per update; a finished seed would otherwise ride along, masked).
    However it ends, every seed's record is closed (results file, logger run) and the real
    collectors and envs are shut."""
    with contextlib.ExitStack() as stack:
        return _train_seeds_in(cfg, task, cfgs, resumes, summaries, stop, stack)


def _train_seeds_in(
    cfg: DictConfig,
    task: Task,
    cfgs: list[DictConfig],
    resumes: list[Resume | None],
    summaries: list[RunSummary],
    stop: StopOnSignal,
    stack: contextlib.ExitStack,
) -> bool:
    """:func:`_train_seeds`'s body; what it opens is closed by ``stack``."""
    if cfg.compile:
        # each batch compiles its own graphs: an earlier batch's (before a regroup, or an
        # earlier job of a sequential sweep) would count against dynamo's recompile limit, 8
        # per function, past which the stacked networks silently run eager
        torch._dynamo.reset()
    algo = cfg.algo
    group = make_seed_group(cfgs, task)  # seeds torch's RNG per seed as it builds them
    seeds, learner = group.seeds, group.learner
    for c in seeds:  # closed last; the real envs are closed by their collectors
        stack.callback(c.eval_env.close)
    np.random.seed(cfgs[0].seed)
    records = [
        stack.enter_context(
            SeedRecord(
                one,
                task,
                partial(RunCheckpoint, components=c, every=one.checkpoint_every),
                res,
                summary,
            )
        )
        for one, c, res, summary in zip(cfgs, seeds, resumes, summaries, strict=True)
    ]
    real = RealEpisodes.of_seeds(seeds, learner, algo)
    stack.callback(real.shutdown)
    for record in records:  # last, so the continuation draws exactly what the original would
        if record.checkpoint.resumed:
            record.checkpoint.restore_rng()
    first = min(r.episode for r in records)
    bar = tqdm(
        range(first, cfg.episodes),
        initial=first,
        total=cfg.episodes,
        disable=not cfg.progress,
        desc=f"{task.name}/{algo.name}" + (f" ×{len(seeds)} seeds" if len(seeds) > 1 else ""),
    )
    stack.callback(bar.close)
    regroup = False
    for _ in bar:
        active = [k for k, record in enumerate(records) if not record.finished]
        if not active:
            break
        timers = {k: PhaseTimer() for k in active}
        episodes = {k: records[k].episode for k in active}
        # 1. one real episode per seed (SAC also learns here, once per real step)
        env_seeds = [cfgs[k].seed * 100_003 + episodes[k] for k in active]
        collected = real.collect(active, list(episodes.values()), env_seeds, list(timers.values()))
        data = dict(zip(active, collected, strict=True))
        metrics = {}
        for k in active:
            records[k].state["env_steps"] += data[k].shape[0]
            metrics[k] = real_episode_metrics(task, data[k])
            metrics[k] |= critic_on_real_episode(learner, k, data[k], algo.sac.gamma)
        if group.model_env is not None:
            # 2. the model on the new episode, the ball; the first fit (lines 3–7, 12–13)
            for k in active:
                model = seeds[k].model
                with timers[k]("model"):
                    metrics[k] |= model.observe(episodes[k], data[k], seeds[k].real_buffer)
                    if model.fitted_at(episodes[k]):
                        _write_equations(records[k], model, task)
            # 3. imagination with a learner update per imagined batch (lines 17–31)
            n_steps = [
                _n_imagined(cfg, data[k].shape[0]) if k in data and seeds[k].model.is_fitted else 0
                for k in range(len(seeds))
            ]
            started = time.perf_counter()
            imagined = _imagine(group, cfg, n_steps)
            shared = time.perf_counter() - started
            # 4. refit on all real data (line 32)
            for k in active:
                if n_steps[k]:
                    timers[k].seconds["imagine"] += shared
                    metrics[k] |= imagined[k]
                    started = time.perf_counter()
                    if seeds[k].model.refit(episodes[k], seeds[k].real_buffer):
                        _write_equations(records[k], seeds[k].model, task)
                        timers[k].seconds["refit"] += time.perf_counter() - started
                metrics[k] |= seeds[k].model.metrics()
        updates = learner.updates
        for k, losses in zip(range(len(seeds)), learner.pop_metrics(), strict=True):
            if k in metrics:
                metrics[k] |= {**losses, "loss/updates": float(updates[k])}  # updates so far
        # 5. evaluation, then the records; then the checkpoints, one stop decision for all
        for k in active:
            eval_return = None
            if algo.eval_episodes and (episodes[k] + 1) % algo.eval_every == 0:
                with timers[k]("eval"):
                    eval_return = evaluate_policy(
                        seeds[k].eval_env, seeds[k].policy, cfgs[k], episodes[k]
                    )
                metrics[k]["eval/return"] = eval_return
            metrics[k] |= timers[k].metrics()
            records[k].finish_episode(data[k].shape[0], metrics[k], eval_return)
        stopping = stop.requested  # read once: a later signal is seen after the next round
        ended = [k for k in active if records[k].finished]
        stopped_early = any(records[k].episode < cfg.episodes for k in ended)
        regroup = stopped_early and not stopping and any(not r.finished for r in records)
        for k in active:
            with timers[k]("checkpoint"):
                force = records[k].finished or stopping or regroup
                records[k].checkpoint.save(records[k].episode, force=force)
        returns = [records[k].summary.returns[-1] for k in active]
        bar.set_postfix(ret=f"{np.mean(returns):.1f}", steps=records[active[0]].state["env_steps"])
        if stopping:
            for record in records:
                record.summary.stopped_by = stop.signal_name
            break
        if regroup:
            break
    return regroup


def _write_equations(record: SeedRecord, model, task: Task) -> None:
    """The fitted SINDy model's equations into the seed's ``equations.txt`` (a model learner
    of one's own without a ``sindy`` writes none)."""
    sindy = getattr(model, "sindy", None)
    if sindy is not None:
        record.write_equations(sindy, task)


def _n_imagined(cfg: DictConfig, episode_length: int) -> int:
    """``N_m``: ``algo.imagined_steps``, or ``algo.imagined_steps_per_real_step`` × the real
    episode's length."""
    if cfg.algo.imagined_steps is not None:
        return int(cfg.algo.imagined_steps)
    return max(1, round(cfg.algo.imagined_steps_per_real_step * episode_length))


def _imagine(group: SeedGroup, cfg: DictConfig, n_steps: list[int]) -> list[dict[str, float]]:
    """This Dyna phase: ``n_steps[k]`` imagined batches of seed ``k``, a learner update on
    each; consumed directly (OSCAR) or through the imagined buffers (SINDy-SAC,
    ``algo.imagined_buffer_size``), with real rows mixed in where ``algo.real_fraction`` asks
    (their model: each ball's current centre). Returns the rollouts' metrics per seed."""
    seeds, algo = group.seeds, cfg.algo
    if not any(n_steps):
        return [{} for _ in seeds]
    buffers = None if seeds[0].imagined_buffer is None else [c.imagined_buffer for c in seeds]
    real = None
    if OmegaConf.select(cfg, "algo.real_fraction", default=0.0):
        dtype = seeds[0].sampler.dtype
        centers = torch.stack([c.sampler.ball.center.to(dtype) for c in seeds])  # [K, p, d]
        n = max(1, round(algo.real_fraction * algo.imagined_batch))
        real = RealRows([c.real_buffer for c in seeds], centers, n)
    imagination = Imagination(
        group.model_env,
        group.imagine_policy,
        buffers=buffers,
        batch_size=algo.get("batch_size", algo.imagined_batch),  # SINDy-SAC samples its own
        with_models=bool(algo.model_in_state),
        real=real,
    )
    for batch, active in imagination.batches(n_steps):
        group.learner.update(batch, active=active)
    return imagination.metrics
