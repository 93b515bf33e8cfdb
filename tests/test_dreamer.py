"""DreamerV3 assembled from TorchRL's V3 components (``torchrl_oscar.agents.dreamer``): the
reference's values reach every object, the actor head's bounds, acting in the env's own bounds
(Pendulum's ±2), the world model learning real MountainCar and Acrobot data, every loss moving
its parameters, and an exact resume."""

from __future__ import annotations

import dataclasses
import io
import math
import re
import warnings

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from torchrl_oscar.agents.dreamer import (
    REPLAY_KEYS,
    BoundedNormalHead,
    DreamerV3Settings,
    make_dreamer_v3,
)
from torchrl_oscar.envs import make_env
from torchrl_oscar.results import read_run
from torchrl_oscar.training import ConfigError, compose, run, validate
from torchrl_oscar.training.checkpointing import latest_checkpoint
from torchrl_oscar.training.systems import make_real_envs

#: small networks with a learning rate that shows learning within tens of updates
SMALL = dict(deter=32, hidden=16, stoch=8, classes=4, lr=3e-3, warmup=0)
BATCH, LENGTH = 4, 16


def _collect(agent, task: str, frames: int, max_steps: int, seed: int = 0) -> TensorDict:
    """Real transitions from TorchRL's ``Collector`` with the agent's acting policy."""
    env = TransformedEnv(make_env(task, seed=seed, max_steps=max_steps), agent.env_transforms())
    torch.manual_seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        collector = Collector(env, agent.policy, frames_per_batch=frames, total_frames=frames)
    [data] = list(collector)
    collector.shutdown()
    return data


def test_settings_reject_bad_values_naming_the_field() -> None:
    with pytest.raises(ValueError, match="deter .* multiple of blocks"):
        DreamerV3Settings(deter=100, blocks=8)
    with pytest.raises(ValueError, match="min_std < max_std"):
        DreamerV3Settings(min_std=1.0, max_std=0.5)
    with pytest.raises(ValueError, match="lr must be >= 0"):
        DreamerV3Settings(lr=-1.0)
    with pytest.raises(ValueError, match="hidden must be a positive int"):
        DreamerV3Settings(hidden=0)
    with pytest.raises(ValueError, match="obs_dim and action_dim"):
        make_dreamer_v3(0, 1)


def test_defaults_are_the_reference_size1m_preset_with_the_papers_learning_rate() -> None:
    s = DreamerV3Settings()
    assert (s.deter, s.hidden, s.stoch, s.classes, s.blocks) == (512, 64, 32, 4, 8)
    assert (s.unimix, s.free_nats, s.dyn_scale, s.rep_scale) == (0.01, 1.0, 1.0, 0.1)
    assert (s.imagination_horizon, s.lmbda, s.entropy) == (15, 0.95, 3e-4)
    assert (s.return_norm_low, s.return_norm_high, s.return_norm_rate) == (0.05, 0.95, 0.01)
    assert (s.slow_critic_rate, s.slow_critic_regularization, s.replay_value_scale) == (
        0.02,
        1.0,
        0.3,
    )
    assert (s.lr, s.agc, s.eps, s.warmup) == (4e-5, 0.3, 1e-20, 1000)  # the paper's η = 4e-5
    assert s.continuation_target == pytest.approx(0.997, abs=1e-4)  # the paper's γ = 0.997


def test_every_torchrl_default_that_differs_from_the_reference_is_set_explicitly() -> None:
    s = DreamerV3Settings(deter=16, hidden=8, stoch=4)
    agent = make_dreamer_v3(2, 1, s)
    rollout = agent.world_model[2]
    prior, posterior = rollout.rssm_prior.module, rollout.rssm_posterior.module
    assert prior.recurrent_model == "block_gru" and prior.unimix == 0.01
    assert posterior.unimix == 0.01
    norms = [type(m).__name__ for m in posterior.modules() if "RMSNorm" in type(m).__name__]
    assert norms  # use_rms_norm=True (the default builds Linear-SiLU-Linear)
    assert rollout._fast_path  # the wiring takes TorchRL's tensor path, not the per-step loop
    model = agent.loss.model_loss
    assert (model.kl_mode, model.unimix, model.free_bits) == ("separate", 0.01, 1.0)
    assert (model.lambda_dynamic, model.lambda_representation) == (1.0, 0.1)
    assert model.lambda_continue == 1.0 and model.detach_output is False
    assert model.continue_target_scale == pytest.approx(1 - 1 / 333)
    assert model.reco_symlog and model.reward_two_hot
    actor = agent.loss.actor_loss
    assert actor.use_reinforce is True and actor.return_normalization is True
    assert (actor.imagination_horizon, actor.entropy_bonus) == (15, 3e-4)
    assert float(actor.value_estimator.gamma) == 1.0  # the continuation discounts, once
    assert float(actor.value_estimator.lmbda) == pytest.approx(0.95)
    value = agent.loss.value_loss
    assert (value.value_loss, value.slow_critic_regularization) == ("two_hot", 1.0)
    assert agent.slow_critic.eps == pytest.approx(1 - 0.02)  # SoftUpdate's eps = 1 - τ
    assert agent.loss.replay_value_loss_weight == 0.3 and agent.loss.continuation_horizon == 333
    assert agent.optimizer.defaults["lr"] == 4e-5 and agent.optimizer.defaults["agc"] == 0.3
    assert agent.optimizer.defaults["warmup_steps"] == 1000
    optimised = {id(p) for group in agent.optimizer.param_groups for p in group["params"]}
    for part in (agent.world_model, agent.actor, agent.loss.value_loss):
        assert {id(p) for p in part.parameters()} <= optimised  # one optimiser over all of it


def test_bounded_normal_head_keeps_loc_and_scale_in_range_and_starts_near_zero() -> None:
    torch.manual_seed(0)
    head = BoundedNormalHead(12, 2, hidden=16, depth=2, min_std=0.1, max_std=1.0)
    belief, state = torch.randn(256, 8), torch.randn(256, 4)
    loc, scale = head(belief, state)
    assert loc.abs().max() < 0.05  # output layers at 1 % of the usual init
    assert scale.sub(0.9 * torch.sigmoid(torch.tensor(2.0)) + 0.1).abs().max() < 0.05
    with torch.no_grad():
        for layer in (head.mean, head.std):
            layer.weight.normal_(0.0, 100.0)
    loc, scale = head(belief, state)
    assert loc.abs().max() <= 1 and loc.abs().max() > 0.99
    assert scale.min() >= 0.1 and scale.max() <= 1.0 and scale.max() - scale.min() > 0.8


def test_acting_carries_the_filtered_latent_and_clips_the_action_in_the_env() -> None:
    agent = make_dreamer_v3(6, 1, DreamerV3Settings(**SMALL))
    data = _collect(agent, "acrobot", frames=40, max_steps=20)
    assert data["is_init"].squeeze(-1).tolist() == [True] + [False] * 19 + [True] + [False] * 19
    # one-hot categoricals: each row's state sums to the number of latents
    torch.testing.assert_close(data["state"].sum(-1), torch.full((40,), 8.0))
    # the carry: the next step's filter starts from this step's latent, belief and raw action
    torch.testing.assert_close(data["next", "state"], data["state"])
    torch.testing.assert_close(data["next", "previous_action"], data["action"])
    prior = agent.world_model[2].rssm_prior.module
    with torch.no_grad():
        belief = prior._update_belief(data["state"][:-1], data["belief"][:-1], data["action"][:-1])
    inside = ~data["next", "done"].squeeze(-1)[:-1]
    torch.testing.assert_close(belief[inside], data["belief"][1:][inside])
    assert data["action"].abs().max() > 1  # the sampled action, kept for the losses ...
    assert data["next", "observation"].isfinite().all()  # ... and clipped for the env
    assert (data["previous_action"][data["is_init"].squeeze(-1)] == 0).all()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = agent.policy(
            data[:1].select("observation", "state", "belief", "previous_action", "is_init")
        )
    assert td["action"].abs().max() < 1  # the mode is tanh(mean)


def _pendulum_torque(data: TensorDict) -> torch.Tensor:
    """The torque gymnasium's Pendulum-v1 applied at each step, read back from its dynamics
    (``θ̇' = θ̇ + (3g/2l · sin θ + 3/ml² · u) dt``, g = 10, m = l = 1, dt = 0.05): what the env
    received, not what the policy wrote. Steps at the speed limit (|θ̇'| = 8) are dropped."""
    obs, nxt = data["observation"].double(), data["next", "observation"].double()
    torque = ((nxt[:, 2] - obs[:, 2]) / 0.05 - 15.0 * obs[:, 1]) / 3.0
    return torque[nxt[:, 2].abs() < 8.0 - 1e-4]


def test_dreamer_acts_in_the_envs_own_bounds_on_pendulums_two_newton_metres() -> None:
    """Through the loop's own env path (``make_real_envs`` + ``env_transforms``), Pendulum gets
    torques in its full [-2, 2]: twice the clipped, sampled action (the agent's [-1, 1] box),
    for the acting policy, its mode and the warm-up's random actions."""
    cfg = compose(["env=pendulum", "algo=dreamerv3", "env.max_steps=100"])
    env, _ = make_real_envs(cfg)
    agent = make_dreamer_v3(3, 1, DreamerV3Settings(**SMALL))
    env.append_transform(agent.env_transforms())
    assert env.action_spec.space.low.tolist() == [-1.0]  # the agent's box ...
    assert env.action_spec.space.high.tolist() == [1.0]
    torch.manual_seed(0)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        acting = env.rollout(100, agent.policy, break_when_any_done=False)
        warmup = env.rollout(100, None, break_when_any_done=False)  # uniform on the spec
    for data in (acting, warmup):
        torque = _pendulum_torque(data)
        assert torque.numel() > 50
        assert torque.abs().max() <= 2.0 + 1e-3  # ... scaled onto the env's ±2
        assert torque.abs().max() > 1.5  # beyond the [-1, 1] of a clip alone
        inside = data["next", "observation"][:, 2].abs() < 8.0 - 1e-4
        expected = 2.0 * data["action"][inside, 0].clamp(-1.0, 1.0).double()
        torch.testing.assert_close(torque, expected, rtol=0, atol=2e-3)
    assert acting["action"].abs().max() > 1  # the replay keeps the unclipped, unscaled sample
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        agent.actor[0].module.mean.bias.fill_(50.0)  # a saturated mode: tanh(50) = 1
        mode = env.rollout(20, agent.policy, break_when_any_done=False)
    torch.testing.assert_close(mode["action"], torch.ones(20, 1))
    torque = _pendulum_torque(mode)
    torch.testing.assert_close(torque, torch.full_like(torque, 2.0), rtol=0, atol=2e-3)


def test_an_env_without_action_bounds_is_refused_at_its_first_spec_read() -> None:
    """DreamerV3's bounded-normal actor needs bounds to scale to: TorchRL's ActionScaling
    refuses an unbounded action spec before any step is taken."""
    from torchrl.data import Unbounded
    from torchrl.testing.mocking_classes import ContinuousActionVecMockEnv

    agent = make_dreamer_v3(7, 1, DreamerV3Settings(**SMALL))
    env = TransformedEnv(ContinuousActionVecMockEnv(action_spec=Unbounded((7,))))
    env.append_transform(agent.env_transforms())
    with pytest.raises(RuntimeError, match="ActionScaling cannot be used with an Unbounded"):
        env.rollout(2, agent.policy)


@pytest.mark.integration
@pytest.mark.parametrize(
    ("task", "obs_dim", "max_steps"), [("mountaincar", 2, 200), ("acrobot", 6, 200)]
)
def test_world_model_learns_real_transitions(task: str, obs_dim: int, max_steps: int) -> None:
    """On real transitions, within 30 updates the reconstruction loss falls ≥ 2.5× and the reward
    loss ≥ 1.8× (measured: 57× / 2.5× on MountainCar, 3.8× / 2.6× on Acrobot), and the
    continuation head learns (≥ 5×; 15×, 16×) that no step of these episodes terminates."""
    torch.manual_seed(0)
    agent = make_dreamer_v3(obs_dim, 1, DreamerV3Settings(**SMALL))
    replay = agent.replay_buffer(2_000, batch=BATCH, length=LENGTH)
    replay.extend(_collect(agent, task, frames=600, max_steps=max_steps).select(*REPLAY_KEYS))
    history = [agent.update(replay.sample().reshape(BATCH, LENGTH)) for _ in range(30)]

    def mean(key: str, rows) -> float:
        return sum(float(h[key]) for h in rows) / len(rows)

    first, last = history[:3], history[-3:]
    assert mean("loss_model_reco", last) < mean("loss_model_reco", first) / 2.5
    assert mean("loss_model_reward", last) < mean("loss_model_reward", first) / 1.8
    assert mean("loss_model_continue", last) < mean("loss_model_continue", first) / 5
    for h in history:
        assert all(math.isfinite(float(v)) for k, v in h.items() if k.startswith("loss_"))


def test_updates_move_the_world_model_actor_and_critic_and_the_slow_critic_follows() -> None:
    torch.manual_seed(0)
    agent = make_dreamer_v3(2, 1, DreamerV3Settings(**SMALL))
    replay = agent.replay_buffer(2_000, batch=BATCH, length=LENGTH)
    replay.extend(_collect(agent, "mountaincar", frames=200, max_steps=100).select(*REPLAY_KEYS))
    value_loss = agent.loss.value_loss

    def parts() -> dict[str, list[torch.Tensor]]:
        """Every trained tensor, by part (the two-hot bins are constant buffers)."""
        critic, slow = (
            [v for k, v in params.items(True, True) if k[-1] != "bins"]
            for params in (value_loss.value_model_params, value_loss.target_value_model_params)
        )
        return {
            "world_model": list(agent.world_model.parameters()),
            "actor": list(agent.actor.parameters()),
            "critic": critic,
            "slow": slow,
        }

    # the reward and value heads start at zero (outscale 0): the first update moves only the
    # critic's last layer; from the second on, gradients reach every layer
    agent.update(replay.sample().reshape(BATCH, LENGTH))
    before = {part: [t.detach().clone() for t in tensors] for part, tensors in parts().items()}
    metrics = agent.update(replay.sample().reshape(BATCH, LENGTH))
    expected = {"loss_model_reco", "loss_model_reward", "loss_model_dynamic", "loss_model_continue"}
    assert expected | {"loss_actor", "loss_value", "loss_replay_value"} <= set(metrics.keys())
    after = parts()
    for part, old in before.items():
        moved = sum(not torch.equal(a, b) for a, b in zip(old, after[part], strict=True))
        assert moved == len(old), f"{part}: {moved} of {len(old)} tensors moved"
    # the slow critic moved by τ = 0.02 of the way towards the updated critic
    for slow_old, slow_new, critic in zip(
        before["slow"], after["slow"], after["critic"], strict=True
    ):
        torch.testing.assert_close(slow_new, 0.98 * slow_old + 0.02 * critic.detach())


@pytest.mark.integration
def test_a_restored_agent_continues_exactly() -> None:
    """Two updates after a restore equal the original's: the second one depends on the
    optimiser's moments and step count, the return normalisation and the slow critic."""
    torch.manual_seed(0)
    settings = DreamerV3Settings(**SMALL)
    agent = make_dreamer_v3(6, 1, settings)
    replay = agent.replay_buffer(2_000, batch=BATCH, length=LENGTH)
    replay.extend(_collect(agent, "acrobot", frames=200, max_steps=100).select(*REPLAY_KEYS))
    batches = [replay.sample().reshape(BATCH, LENGTH) for _ in range(4)]
    for batch in batches[:2]:
        agent.update(batch.clone())
    saved = io.BytesIO()
    torch.save(agent.state_dict(), saved)  # a copy, as a checkpoint file holds it

    def continue_(learner) -> list:
        torch.manual_seed(123)
        return [learner.update(batch.clone()) for batch in batches[2:]]

    expected = continue_(agent)
    torch.manual_seed(7)  # other initial weights, overwritten by the restore
    restored = make_dreamer_v3(6, 1, settings)
    saved.seek(0)
    restored.load_state_dict(torch.load(saved, weights_only=False))
    for got, want in zip(continue_(restored), expected, strict=True):
        assert set(got.keys()) == set(want.keys())
        for key, value in want.items():
            torch.testing.assert_close(got[key], value, rtol=0, atol=0, msg=str(key))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_an_agent_built_on_the_gpu_acts_in_a_cpu_env_and_updates_there() -> None:
    """``device=`` puts every network, buffer and the imagination env on the device; the real
    env stays on the CPU (what benchmarks/gpu_check_dreamerv3.sh relies on)."""
    device = torch.device("cuda")
    agent = make_dreamer_v3(6, 1, DreamerV3Settings(**SMALL), device=device)
    tensors = [*agent.loss.parameters(), *agent.loss.buffers()]
    assert all(t.device.type == "cuda" for t in tensors)
    assert agent.model_env.device.type == "cuda"
    replay = agent.replay_buffer(2_000, batch=BATCH, length=LENGTH)
    env = make_env("acrobot", seed=0, max_steps=100)
    env.append_transform(agent.env_transforms())
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        data = env.rollout(100, agent.policy, auto_cast_to_device=True)
    replay.extend(data.select(*REPLAY_KEYS))
    metrics = agent.update(replay.sample().reshape(BATCH, LENGTH).to(device))
    assert all(torch.isfinite(v).all() for v in metrics.values())


# --------------------------------------------------------------------------- algo=dreamerv3

#: a seconds-long DreamerV3 run: tiny networks, 80-step episodes, 20 updates per episode
TINY_DREAMER = [
    "algo=dreamerv3",
    "env.max_steps=80",
    "algo.batch_size=4",
    "algo.batch_length=16",
    "algo.train_ratio=16",
    "algo.eval_every=1",
    "algo.dreamer.deter=32",
    "algo.dreamer.hidden=16",
    "algo.dreamer.stoch=8",
    "algo.dreamer.warmup=0",
    "logger=none",
    "progress=false",
]


def test_the_config_holds_every_setting_with_the_reference_values() -> None:
    for env in ("mountaincar", "acrobot", "swingup"):
        cfg = compose([f"env={env}", "algo=dreamerv3"])
        validate(cfg)
        values = OmegaConf.to_container(cfg.algo.dreamer)
        assert set(values) == {f.name for f in dataclasses.fields(DreamerV3Settings)}
        assert DreamerV3Settings(**values) == DreamerV3Settings()
        assert cfg.algo.train_ratio == 256  # "interaction ... limited to 256" (Appendix D)
        assert (cfg.algo.batch_size, cfg.algo.batch_length) == (16, 64)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo.dreamer.deter=100", "algo.dreamer: DreamerV3Settings.deter"),
        ("algo.train_ratio=-1", "algo.train_ratio=-1"),
        ("algo.batch_length=0", "algo.batch_length=0"),
        ("precision=bf16", "precision='bf16'"),
        ("device=cuda", "device='cuda'"),
        ("+algo.dreamer.size=1m", "algo.dreamer.size='1m' is invalid: unknown"),
    ],
)
def test_bad_dreamer_values_fail_before_training_naming_the_key(override, message) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate(compose(["algo=dreamerv3", override]))


@pytest.mark.integration
def test_a_dreamer_run_writes_what_every_run_writes_and_learns_from_its_replay(tmp_path) -> None:
    cfg = compose([*TINY_DREAMER, "env=mountaincar", "episodes=3", f"run_dir={tmp_path}"])
    summary = run(cfg)
    meta, rows = read_run(tmp_path)
    assert (meta.env, meta.algo, meta.seed, meta.ball_scale, meta.train_ratio) == (
        "mountaincar",
        "dreamerv3",
        0,
        None,
        16.0,  # the budget is part of what the run is
    )
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert not any(math.isnan(r["eval_return"]) for r in rows)  # eval_every=1
    assert latest_checkpoint(tmp_path) is not None and (tmp_path / "config.yaml").is_file()
    # 80 real steps per episode x 16 / (4 x 16) = 20 updates per episode, owed from step one
    assert summary.last_metrics["loss/updates"] == 60
    assert math.isfinite(summary.last_metrics["loss/model_reco"])
    assert summary.last_metrics["dreamer/return_scale"] >= 1.0  # max(1, P95 - P5)


@pytest.mark.integration
def test_a_resumed_dreamer_run_continues_exactly(tmp_path) -> None:
    common = [*TINY_DREAMER, "env=acrobot", "algo.eval_every=2"]
    run(compose([*common, "episodes=3", f"run_dir={tmp_path / 'whole'}"]))
    run(compose([*common, "episodes=2", f"run_dir={tmp_path / 'split'}"]))
    run(compose([*common, "episodes=3", f"run_dir={tmp_path / 'split'}", "resume=auto"]))
    _, whole = read_run(tmp_path / "whole")
    _, split = read_run(tmp_path / "split")
    strip = [{k: v for k, v in row.items() if k != "wall_s"} for row in whole]
    assert [{k: v for k, v in row.items() if k != "wall_s"} for row in split] == strip


@pytest.mark.integration
def test_a_dreamer_run_that_holds_the_bar_stops_and_records_it(tmp_path) -> None:
    overrides = [*TINY_DREAMER, "env=acrobot", "env.max_steps=40", f"run_dir={tmp_path}"]
    held = ["stop_when_held=1", "held_return=-1e9"]
    assert run(compose([*overrides, "episodes=3", *held])).stop_reason == "held_goal"
    meta, rows = read_run(tmp_path)
    assert len(rows) == 1
    assert meta.held_goal == {"after_episode": 1, "episodes": 1, "bar": -1e9, "budget": 3}
    run(compose([*overrides, "episodes=3", *held, "resume=auto"]))  # still held: done
    assert len(read_run(tmp_path)[1]) == 1


@pytest.mark.integration
def test_a_list_of_seeds_trains_each_into_its_own_folder(tmp_path) -> None:
    overrides = [*TINY_DREAMER, "env=acrobot", "env.max_steps=40", "episodes=1"]
    summaries = run(compose([*overrides, "seed=[0,1]", f"run_dir={tmp_path}"]))
    assert [s.run_dir for s in summaries] == [tmp_path / "seed0", tmp_path / "seed1"]
    for seed in (0, 1):
        meta, rows = read_run(tmp_path / f"seed{seed}")
        assert meta.seed == seed and len(rows) == 1
