"""How the loop's pieces are connected: each test would fail if one wire were cut or crossed.

Real components at tiny sizes (``training_utils.tiny``), built by the factories the loop uses
or captured from a real :func:`torchrl_oscar.training.run`; nothing of ours is mocked.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
from pathlib import Path

import pytest
import torch
from hydra.utils import instantiate
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from training_utils import tiny

import torchrl_oscar.training.dyna as dyna
from torchrl_oscar import get_task
from torchrl_oscar.results import read_run
from torchrl_oscar.training import compose, run
from torchrl_oscar.training.diagnostics import discounted_returns
from torchrl_oscar.training.factories import REAL_KEYS, Components, make_components

pytestmark = pytest.mark.integration  # trains runs (tiers: tests/conftest.py)


def _overrides(algo: str, env: str, run_dir: Path, *extra: str) -> list[str]:
    """``tiny(...)`` with the logger off."""
    return tiny(algo, env, run_dir, "logger=none", *extra)


def _build(run_dir: Path, algo: str = "oscar", *extra: str, env: str = "mountaincar"):
    """The config and the components :func:`run` would build for it."""
    cfg = compose(_overrides(algo, env, run_dir, *extra))
    torch.manual_seed(cfg.seed)
    return cfg, make_components(cfg, get_task(cfg.env.name))


def _warm_up(c: Components) -> None:
    """One random real episode in the buffer, SINDy fitted and the ball fed with its
    predictions: the state after the loop's first fit."""
    data = c.env.rollout(c.env.max_steps, break_when_any_done=True)
    c.real_buffer.extend(data.select(*REAL_KEYS))
    obs, action, nxt = data["observation"], data["action"], data["next", "observation"]
    c.sindy.fit(obs, action, nxt)
    c.ball.update(c.library(torch.cat([obs, action], -1).double()), c.sindy.predict(obs, action))


def _imagine(c: Components, td=None, steps: int = 1):
    """Imagined ``[1, b]`` transitions as the loop makes them (reset, the learner's stacked
    actors act on ``W_acting``, step)."""
    td = c.model_env.reset() if td is None else td
    policy = c.learner.policy(["observation", "W_acting"])
    transitions = []
    for _ in range(steps):
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = policy(td)
        transition, td = c.model_env.step_and_maybe_reset(td)
        transitions.append(transition)
    return transitions


def _capture_components(monkeypatch) -> list[dict]:
    """Record the components :func:`run` builds and their parameters before any training
    (a pass-through wrapper around the real factory)."""
    built: list[dict] = []
    factory = dyna.make_seed_group

    def recording_factory(cfgs, task):
        group = factory(cfgs, task)
        for c in group.seeds:
            built.append({"components": c, "initial": _parameters(c)})
        return group

    monkeypatch.setattr(dyna, "make_seed_group", recording_factory)
    return built


def _parameters(c: Components) -> dict[str, torch.Tensor]:
    """Copies of what SAC trains for this seed: actor, both critics, their targets, log α."""
    state = c.learner.seed(c.slot).state_dict()
    return {
        f"{name}.{i}": t
        for name in ("actor", "critic", "target_critic", "log_alpha")
        for i, t in enumerate(state[name])
    }


def _result_rows(run_dir: Path) -> list[dict[str, str]]:
    lines = [
        line
        for line in (run_dir / "results.csv").read_text().splitlines()
        if line and not line.startswith("#")
    ]
    return list(csv.DictReader(lines))


# ------------------------------------------------------------------ actor / policy
def test_the_acting_policy_is_the_trained_actor(tmp_path) -> None:
    """The real envs' policy (reads ``W_acting``), the actor (reads ``W``) and the learner's
    stacked actors share the very tensors SAC optimises (the same storage), and after an SAC
    update all of them give the same new outputs."""
    _, c = _build(tmp_path)
    policy, actor = dict(c.policy.named_parameters()), dict(c.actor.named_parameters())
    stack = {p.untyped_storage().data_ptr() for p in c.learner.actor.parameters()}
    assert policy and policy.keys() == actor.keys()
    for name, p in actor.items():
        assert p.data_ptr() == policy[name].data_ptr(), name
        assert p.untyped_storage().data_ptr() in stack, name  # a view of the trained stack

    _warm_up(c)
    state = c.model_env.reset()[0]
    probe = TensorDict(
        {"observation": state["observation"], "W": state["W"], "W_acting": state["W"].clone()},
        batch_size=state.batch_size,
    )
    stacked = c.learner.policy(["observation", "W_acting"])

    def outputs(module, td) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            out = module(td.clone())
        return out["loc"], out["scale"]

    def agree() -> tuple[torch.Tensor, torch.Tensor]:
        mine = outputs(c.policy, probe)
        assert all(torch.equal(a, b) for a, b in zip(outputs(c.actor, probe), mine, strict=True))
        for a, b in zip(outputs(stacked, probe.unsqueeze(0)), mine, strict=True):
            torch.testing.assert_close(a[0], b, rtol=1e-5, atol=1e-6)
        return mine

    before = agree()
    c.learner.update(_imagine(c)[0])
    after = agree()
    assert not torch.equal(after[0], before[0])  # the update moved the policy itself


# -------------------------------------------------------------- ball → real env
def test_the_real_envs_show_the_current_ball_centre(tmp_path) -> None:
    """``BallCenterTransform`` in the real and the evaluation env writes the ball's *current*
    ``Ŵ`` under ``W`` and ``W_acting`` at reset and at every step."""
    _, c = _build(tmp_path)
    for env in (c.env, c.eval_env):
        td = env.reset()
        assert torch.equal(td["W"], torch.zeros(c.ball.n_states, c.ball.n_features))
    gen = torch.Generator().manual_seed(0)

    def feed() -> torch.Tensor:
        phi = torch.randn(40, c.ball.n_features, generator=gen, dtype=torch.float64)
        c.ball.update(phi, torch.randn(40, c.ball.n_states, generator=gen, dtype=torch.float64))
        centre = c.ball.center.to(torch.float32)
        assert centre.abs().min() > 0
        return centre

    for env in (c.env, c.eval_env):
        centre = feed()
        td = env.reset()
        assert torch.equal(td["W"], centre) and torch.equal(td["W_acting"], centre)
        centre = feed()  # the ball changes mid-episode: the next step shows it
        td = env.rand_step(td)
        assert torch.equal(td["next", "W"], centre) and torch.equal(td["next", "W_acting"], centre)


# -------------------------------------------------------------- SINDy → ball
def test_the_ball_is_fed_the_models_predictions_not_the_observed_next_states(
    tmp_path, monkeypatch
) -> None:
    """Algorithm 2, lines 3–7 and 12–13: after two episodes, ``Λ = Σ φφᵀ`` and
    ``P = Σ ŝ' φᵀ`` over every real transition, where ``ŝ'`` is the prediction of the model
    fitted after episode 1 (the warm-up data at the first fit, episode 2 before the refit) —
    neither the observed ``s'`` nor the refitted model's prediction."""
    built = _capture_components(monkeypatch)
    cfg = compose(_overrides("oscar", "mountaincar", tmp_path, "episodes=2"))
    run(cfg)
    c = built[0]["components"]
    data = c.real_buffer[:]
    obs, action, nxt = data["observation"], data["action"], data["next", "observation"]
    n_first = int(data["next", "done"].reshape(-1).nonzero()[0]) + 1  # episode 1's length
    assert 0 < n_first < len(data)

    first_fit = instantiate(cfg.algo.sindy)(library=c.library, n_states=c.task.obs_dim, seed=0)
    first_fit.fit(obs[:n_first], action[:n_first], nxt[:n_first])
    phi = c.library(torch.cat([obs, action], -1).double())

    def cross(targets: torch.Tensor) -> torch.Tensor:
        return targets.double().mT @ phi

    expected = cross(first_fit.predict(obs, action))
    assert int(c.ball.count) == len(data)
    torch.testing.assert_close(c.ball.gram, phi.mT @ phi, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(c.ball.cross, expected, rtol=1e-9, atol=1e-10)
    # the alternatives differ from what was fed by 10x the tolerance of the check above, so
    # it tells them apart (on MountainCar the fit is close: predictions are near s')
    margin = 10 * (1e-10 + 1e-9 * float(expected.abs().max()))
    assert float((c.ball.cross - cross(nxt)).abs().max()) > margin  # not s'
    assert float((c.ball.cross - cross(c.sindy.predict(obs, action))).abs().max()) > margin


def test_the_model_metrics_measure_the_model_on_the_episode_it_was_not_fitted_on(
    tmp_path, monkeypatch
) -> None:
    """``model/one_step_mse`` of episode 2 is the mean squared error of the model fitted
    after episode 1 on episode 2's transitions; the ratio divides by "next = current"."""
    built = _capture_components(monkeypatch)
    cfg = compose(_overrides("oscar", "mountaincar", tmp_path, "episodes=2"))
    summary = run(cfg)
    c = built[0]["components"]
    data = c.real_buffer[:]
    obs, action = data["observation"].double(), data["action"].double()
    nxt = data["next", "observation"].double()
    n_first = int(data["next", "done"].reshape(-1).nonzero()[0]) + 1
    first_fit = instantiate(cfg.algo.sindy)(library=c.library, n_states=c.task.obs_dim, seed=0)
    first_fit.fit(obs[:n_first], action[:n_first], nxt[:n_first])
    later = slice(n_first, None)
    error = first_fit.predict(obs[later], action[later]) - nxt[later]
    mse = float(error.pow(2).mean())
    persistence = float((obs[later] - nxt[later]).pow(2).mean())
    metrics = summary.last_metrics
    assert metrics["model/one_step_mse"] == pytest.approx(mse, rel=1e-9)
    assert metrics["model/persistence_mse"] == pytest.approx(persistence, rel=1e-9)
    assert metrics["model/one_step_error_ratio"] == pytest.approx(mse / persistence, rel=1e-9)


@pytest.mark.parametrize("crash_in", ["results_write", "checkpoint_save"])
def test_a_kill_between_row_and_checkpoint_leaves_no_duplicate_or_missing_row(
    tmp_path, monkeypatch, crash_in
) -> None:
    """Die in the 3rd results write or the 3rd checkpoint save, resume: the rows are the
    uninterrupted run's (each episode once: rows past the checkpoint are dropped, and no
    checkpoint is ever ahead of the results)."""
    from torchrl_oscar.results import ResultsWriter, read_run
    from torchrl_oscar.training.checkpointing import RunCheckpoint

    base = ["episodes=4", "checkpoint_every=1", "logger=none"]
    run(compose(tiny("sac", "mountaincar", tmp_path / "straight", *base)))
    owner, name = (
        (ResultsWriter, "write") if crash_in == "results_write" else (RunCheckpoint, "save")
    )
    original = getattr(owner, name)
    calls = {"n": 0}

    def crash_at_third(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("simulated kill")
        return original(self, *args, **kwargs)

    split = tmp_path / "split"
    monkeypatch.setattr(owner, name, crash_at_third)
    with pytest.raises(RuntimeError, match="simulated kill"):
        run(compose(tiny("sac", "mountaincar", split, *base)))
    monkeypatch.setattr(owner, name, original)
    run(compose(tiny("sac", "mountaincar", split, *base, f"resume={split}")))

    def rows(run_dir):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in read_run(run_dir)[1]]

    assert [int(r["episode"]) for r in rows(split)] == [1, 2, 3, 4]
    assert rows(split) == rows(tmp_path / "straight")


# ------------------------------------------------------------------ SAC targets
@pytest.mark.parametrize("tau", [None, 0.25])
def test_target_critics_move_by_polyak_averaging_with_the_configured_tau(tmp_path, tau) -> None:
    """After each ``learner.update``: target ← (1 − τ)·target + τ·online (updated) critics."""
    extra = [] if tau is None else [f"algo.sac.tau={tau}"]
    cfg, c = _build(tmp_path, "oscar", *extra)
    tau = float(cfg.algo.sac.tau)
    learner = c.learner

    def flat(module) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in module.named_parameters()}

    online, target = flat(learner.critic), flat(learner.target_critic)
    assert online.keys() == target.keys()
    assert all(torch.equal(online[k], target[k]) for k in online)  # targets start as copies
    _warm_up(c)
    transitions = _imagine(c, steps=3)
    for transition in transitions:
        before = flat(learner.target_critic)
        c.learner.update(transition)
        online, target = flat(learner.critic), flat(learner.target_critic)
        for k in online:
            expected = (1 - tau) * before[k] + tau * online[k]
            torch.testing.assert_close(target[k], expected, rtol=1e-6, atol=1e-7)
        # the step is far above the tolerance, so τ = 0 or τ = 1 would fail above
        assert max(float((online[k] - before[k]).abs().max()) for k in online) * tau > 1e-6
        assert max(float((online[k] - target[k]).abs().max()) for k in online) > 1e-6


# ------------------------------------------------------------------ results file
def test_results_rows_hold_what_the_readme_documents(tmp_path, monkeypatch) -> None:
    """``results.csv``: the README's columns in its order, one row per real episode;
    ``env_steps`` accumulates ``length``, ``return`` is the sum of the episode's rewards in
    the real replay buffer, ``eval_return`` is filled on evaluation episodes only (MountainCar
    pays ``-0.1 a²`` per step: a 60-step episode returns at least -6) and ``wall_s`` never
    decreases."""
    built = _capture_components(monkeypatch)
    overrides = _overrides("sac", "mountaincar", tmp_path, "episodes=3", "algo.eval_every=2")
    summary = run(compose(overrides))
    lines = (tmp_path / "results.csv").read_text().splitlines()
    header = next(csv.reader(line for line in lines if not line.startswith("#")))
    assert header == ["episode", "env_steps", "return", "length", "wall_s", "eval_return"]
    rows = _result_rows(tmp_path)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    lengths = [int(r["length"]) for r in rows]
    assert all(0 < n <= 60 for n in lengths)
    assert [int(r["env_steps"]) for r in rows] == list(itertools.accumulate(lengths))
    returns = [float(r["return"]) for r in rows]
    assert returns == pytest.approx(summary.returns)
    rewards = built[0]["components"].real_buffer[:]["next", "reward"].reshape(-1)
    assert len(rewards) == sum(lengths)
    stored = [float(r.sum()) for r in rewards.split(lengths)]
    assert returns == pytest.approx(stored, rel=1e-5, abs=1e-6)
    assert [r["eval_return"] != "" for r in rows] == [False, True, False]
    assert -6.0 <= float(rows[1]["eval_return"]) <= 0.0
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls) and walls[0] > 0


# ------------------------------------------------------------------ stop_at_return
def test_stop_at_return_stops_after_the_first_episode_that_reaches_it(tmp_path) -> None:
    """A bar every episode clears: one episode, results and checkpoint end there (resuming
    without the bar continues at episode 2)."""
    overrides = _overrides("sac", "mountaincar", tmp_path, "episodes=3")
    summary = run(compose([*overrides, "stop_at_return=-1e9"]))
    assert len(summary.returns) == 1
    assert [int(r["episode"]) for r in _result_rows(tmp_path)] == [1]
    resumed = run(compose([*overrides, f"resume={tmp_path}"]))
    assert len(resumed.returns) == 2  # the checkpoint held episode 1
    assert [int(r["episode"]) for r in _result_rows(tmp_path)] == [1, 2, 3]


def test_a_bar_no_episode_reaches_runs_every_episode(tmp_path) -> None:
    summary = run(
        compose(_overrides("sac", "mountaincar", tmp_path, "episodes=3", "stop_at_return=1e9"))
    )
    assert len(summary.returns) == 3
    assert [int(r["episode"]) for r in _result_rows(tmp_path)] == [1, 2, 3]


# ------------------------------------------------------------------ stop_when_held
def _first_held(returns: list[float], hold: int, bar: float, solved: float) -> int | None:
    """Brute force: the first episode by which some return reached ``solved`` and whose last
    ``hold`` returns all reached ``bar``."""
    for e in range(hold, len(returns) + 1):
        if max(returns[:e]) >= solved and min(returns[e - hold : e]) >= bar:
            return e
    return None


def test_a_solved_run_that_holds_the_bar_stops_and_records_it_others_go_on(
    tmp_path, monkeypatch
) -> None:
    """``stop_when_held=2`` on MountainCar with the solving bar moved into the range of a tiny
    run's returns: the stop lands where a brute-force look at the free run's returns says
    (solved first, then two returns at ``held_return``), ``run.json`` says so, and a run that
    holds the bar without having solved, or reaches it without holding it, goes on."""
    no_eval = "algo.eval_episodes=0"  # only training returns count
    free = run(compose(_overrides("sac", "mountaincar", tmp_path / "free", "episodes=4", no_eval)))
    returns = free.returns
    low, second, high = min(returns), sorted(returns)[1], max(returns)
    cases = {  # name: (solving bar, held_return)
        "never_solved": (1e9, low),
        "solved_last": (high, low),
        "solved_first": (low, second),
        "reached_not_held": (low, high),
    }
    for name, (solved, bar) in cases.items():
        task = dataclasses.replace(get_task("mountaincar"), solved_return=solved)
        monkeypatch.setattr(dyna, "make_task", lambda _cfg, task=task: task)
        run_dir = tmp_path / name
        extra = ("episodes=4", no_eval, "stop_when_held=2", f"held_return={bar}")
        summary = run(compose(_overrides("sac", "mountaincar", run_dir, *extra)))
        expected = _first_held(returns, 2, bar, solved)
        meta, rows = read_run(run_dir)
        assert [r["return"] for r in rows] == pytest.approx(returns[: expected or 4]), name
        if expected is None:
            assert meta.held_goal is None and summary.stop_reason is None, name
        else:
            assert summary.stop_reason == "held_goal", name
            assert meta.held_goal == {
                "after_episode": expected,
                "episodes": 2,
                "bar": pytest.approx(bar),
                "budget": 4,
            }, name
    assert _first_held(returns, 2, low, 1e9) is None  # held, never solved: it went on
    assert _first_held(returns, 2, low, high) == max(2, returns.index(high) + 1)
    assert _first_held(returns, 2, high, low) is None  # the highest is reached, not held


def test_a_rerun_keeps_a_held_run_stopped_and_one_without_the_rule_continues_it(tmp_path) -> None:
    """Acrobot cut at 40 steps: every return is at least -40, above the solving bar -100."""
    overrides = _overrides("sac", "acrobot", tmp_path, "episodes=3", "env.max_steps=40")
    held = [*overrides, "stop_when_held=1", "held_return=-1e9"]
    assert run(compose(held)).stop_reason == "held_goal"
    again = run(compose([*held, "resume=auto"]))  # a sweep rerun: nothing more to do
    assert again.returns == [] and len(read_run(tmp_path)[1]) == 1
    run(compose([*overrides, "resume=auto"]))
    meta, rows = read_run(tmp_path)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert meta.held_goal is None  # it ran on: no longer a run that stopped early
    assert [r["after_episode"] for r in meta.resumes] == [1]


# ------------------------------------------------------------------ SAC trained
@pytest.mark.parametrize("algo", ["oscar", "sindy_sac", "sac"])
def test_a_smoke_run_really_trains_sac(algo, tmp_path, monkeypatch) -> None:
    """Every actor, critic and target tensor and log α moved during a tiny run, the number of
    SAC updates is the loop's (OSCAR: ``N_m`` per episode from the first fit on; SAC: one per
    real step after the warm-up), and every reported loss is finite."""
    built = _capture_components(monkeypatch)
    cfg = compose(_overrides(algo, "mountaincar", tmp_path, "episodes=2"))
    summary = run(cfg)
    c, initial = built[0]["components"], built[0]["initial"]
    final = _parameters(c)
    assert final.keys() == initial.keys()
    unmoved = [k for k in initial if torch.equal(initial[k], final[k])]
    assert not unmoved, unmoved
    lengths = [int(r["length"]) for r in _result_rows(tmp_path)]
    if algo == "oscar":
        assert c.learner.updates[c.slot] == cfg.episodes * cfg.algo.imagined_steps
    elif algo == "sac":
        assert c.learner.updates[c.slot] == sum(lengths[cfg.algo.warmup_episodes :])
    else:
        assert c.learner.updates[c.slot] > 0
    losses = {**summary.first_losses, **summary.last_metrics}
    losses = {k: v for k, v in losses.items() if k.startswith("loss/")}
    assert {"loss/actor", "loss/qvalue", "loss/alpha"} <= losses.keys()
    assert all(math.isfinite(v) for v in losses.values()), losses


# ------------------------------------------------------------------ user sampler
def test_a_user_sampler_draws_every_imagined_model(tmp_path) -> None:
    """``algo.sampler._target_`` swaps the sampler for every model imagination uses: with a
    sampler that only returns the centre, every ``W`` and ``W_acting`` is ``Ŵ``."""
    _, c = _build(tmp_path, "oscar", "algo.sampler._target_=custom_components.CenterOnlySampler")
    _warm_up(c)
    centre = c.ball.center.to(torch.float32)
    for transition in _imagine(c, steps=2):
        for key in ("W", "W_acting", ("next", "W"), ("next", "W_acting")):
            assert torch.equal(transition[key], centre.expand_as(transition[key])), key


# ------------------------------------------------------------------ critic diagnostics
def test_discounted_returns_are_the_brute_force_sums() -> None:
    rewards = torch.tensor([1.0, -2.0, 0.5, 3.0])
    gamma = 0.9
    expected = [sum(gamma**i * float(r) for i, r in enumerate(rewards[t:])) for t in range(4)]
    torch.testing.assert_close(discounted_returns(rewards, gamma).tolist(), expected)


def test_the_logged_critic_diagnostics_are_q_and_returns_of_the_real_episode(
    tmp_path, monkeypatch
) -> None:
    """``critic/q_real`` is the mean of min(Q1, Q2) of this seed's critics on the real episode
    just collected (computed before the episode's updates), ``critic/mc_return`` the mean
    discounted return from each of its states."""
    built = _capture_components(monkeypatch)
    captured = {}
    original = dyna.critic_on_real_episode

    def spy(learner, slot, data, gamma):
        out = original(learner, slot, data, gamma)
        pair = learner.critic_members[2 * slot : 2 * slot + 2]
        inputs = [data.get(k) for k in learner.critic_in_keys]
        with torch.no_grad():
            q = torch.minimum(pair[0](*inputs), pair[1](*inputs)).squeeze(-1)
        captured["q"], captured["rewards"], captured["gamma"] = q, data["next", "reward"], gamma
        return out

    monkeypatch.setattr(dyna, "critic_on_real_episode", spy)
    summary = run(compose(_overrides("oscar", "mountaincar", tmp_path, "episodes=2")))
    metrics = summary.last_metrics
    assert built and metrics["critic/q_real"] == pytest.approx(float(captured["q"].mean()))
    rewards = captured["rewards"].reshape(-1).double()
    returns = [
        sum(captured["gamma"] ** i * float(r) for i, r in enumerate(rewards[t:]))
        for t in range(len(rewards))
    ]
    assert metrics["critic/mc_return"] == pytest.approx(sum(returns) / len(returns), rel=1e-6)
    assert metrics["critic/q_bias"] == pytest.approx(
        metrics["critic/q_real"] - metrics["critic/mc_return"], rel=1e-6, abs=1e-9
    )
