"""The Learner protocol's general path: any TorchRL loss behind :class:`LossLearner`, K of them
behind :class:`PerSeedLearners`, and the ``algo/loss`` choice that trains OSCAR with TD3."""

from __future__ import annotations

import copy

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, SoftUpdate, TD3Loss
from training_utils import tiny

from torchrl_oscar import make_env
from torchrl_oscar.agents import (
    Learner,
    LossLearner,
    PerSeedLearners,
    ReadingKeys,
    SACLearner,
    loss_optimizers,
    make_actor,
    make_critic,
    make_deterministic_actor,
    with_exploration_noise,
)
from torchrl_oscar.results import read_run
from torchrl_oscar.training import ConfigError, compose, run, validate
from torchrl_oscar.training.checkpointing import check_same_run, run_config

LR = {"actor": 3e-4, "qvalue": 1e-3, "alpha": 3e-4}


def _specs():
    env = make_env("mountaincar", seed=0)
    return env, env.observation_spec_unbatched, env.action_spec_unbatched


def _batch(env, n: int = 32):
    torch.manual_seed(1)
    return env.rollout(n, break_when_any_done=False)


def _sac(seed: int = 0):
    env, obs, act = _specs()
    torch.manual_seed(seed)
    actor = make_actor(obs, act, in_keys=["observation"], num_cells=[16, 16])
    critic = make_critic(obs, act, in_keys=["observation"], num_cells=[16, 16])
    loss = SACLoss(actor, critic, num_qvalue_nets=2, action_spec=act, loss_function="l2")
    loss.make_value_estimator(gamma=0.99)
    return env, actor, loss


def _td3(seed: int = 0):
    env, obs, act = _specs()
    torch.manual_seed(seed)
    actor = make_deterministic_actor(obs, act, in_keys=["observation"], num_cells=[16, 16])
    critic = make_critic(obs, act, in_keys=["observation"], num_cells=[16, 16])
    loss = TD3Loss(actor, critic, action_spec=act, loss_function="l2")
    loss.make_value_estimator(gamma=0.99)
    return env, actor, act, loss


def test_a_loss_learner_step_is_the_hand_written_torchrl_step() -> None:
    """One update = TorchRL's SAC recipe written out: the loss terms summed, one backward, an
    Adam step per network, a soft target update (same parameters, batch and random draws)."""
    env, actor, loss = _sac()
    reference = copy.deepcopy(loss)
    learner = LossLearner(
        loss, loss_optimizers(loss, LR), policy=actor, target_updater=SoftUpdate(loss, tau=0.1)
    )
    assert isinstance(learner, Learner)
    batch = _batch(env)
    optimizers = loss_optimizers(reference, LR)
    updater = SoftUpdate(reference, tau=0.1)
    torch.manual_seed(5)
    learner.update(batch.clone().unsqueeze(0))
    torch.manual_seed(5)
    out = reference(batch.clone())
    (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
    for optimizer in optimizers.values():
        optimizer.step()
    updater.step()
    for (name, got), want in zip(loss.named_parameters(), reference.parameters(), strict=True):
        torch.testing.assert_close(got, want, rtol=0, atol=0, msg=name)
    targets = zip(
        loss.target_qvalue_network_params.flatten_keys().values(),
        reference.target_qvalue_network_params.flatten_keys().values(),
        strict=True,
    )
    for got, want in targets:
        torch.testing.assert_close(got, want, rtol=0, atol=0)
    (metrics,) = learner.pop_metrics()
    assert metrics["loss/actor"] == pytest.approx(out["loss_actor"].item(), rel=1e-6)
    assert {"loss/qvalue", "loss/alpha", "loss/alpha_value", "loss/entropy"} <= set(metrics)
    assert learner.pop_metrics() == [{}] and learner.updates == [1]


def test_td3_trains_its_actor_and_targets_every_second_update_and_explores() -> None:
    env, actor, act, loss = _td3()
    policy = with_exploration_noise(actor, act, sigma=0.3)
    learner = LossLearner(
        loss,
        loss_optimizers(loss, LR),
        policy=policy,
        target_updater=SoftUpdate(loss, tau=0.5),
        every={"loss_actor": 2},
    )
    batch = _batch(env).unsqueeze(0)

    def snapshot():
        return (
            [p.detach().clone() for p in loss.actor_network_params.flatten_keys().values()],
            [p.detach().clone() for p in loss.qvalue_network_params.flatten_keys().values()],
            [p.clone() for p in loss.target_qvalue_network_params.flatten_keys().values()],
        )

    changed = []
    for _ in range(4):
        before = snapshot()
        learner.update(batch.clone())
        after = snapshot()
        changed.append(
            [
                any(not torch.equal(a, b) for a, b in zip(x, y, strict=True))
                for x, y in zip(before, after, strict=True)
            ]
        )
    # [actor, critics, targets] per update: the actor at updates 1 and 3, the targets after 2 and 4
    assert changed == [
        [True, True, False],
        [False, True, True],
        [True, True, False],
        [False, True, True],
    ]
    td = env.reset()
    with torch.no_grad():
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            mode = policy(td.clone())["action"]
        with set_exploration_type(ExplorationType.RANDOM):
            noisy = policy(td.clone())["action"]
    assert not torch.equal(mode, noisy)  # noise only when exploring
    assert torch.equal(mode, actor(td.clone())["action"])
    assert bool(act.is_in(noisy))  # projected into the action bounds


def test_per_seed_learners_update_only_the_active_seeds_and_act_per_seed() -> None:
    (env, actor0, loss0), (_, actor1, loss1) = _sac(0), _sac(1)
    learners = PerSeedLearners(
        [
            LossLearner(loss, loss_optimizers(loss, LR), policy=actor)
            for loss, actor in ((loss0, actor0), (loss1, actor1))
        ]
    )
    before = [p.detach().clone() for p in loss1.parameters()]
    batch = torch.stack([_batch(env), _batch(env)])
    learners.update(batch, active=torch.tensor([True, False]))
    assert learners.updates == [1, 0]
    assert all(torch.equal(a, b) for a, b in zip(before, loss1.parameters(), strict=True))
    td = torch.stack([env.reset(), env.reset()])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        actions = learners.policy()(td.clone())["action"]
        own = [actor(td[k].clone())["action"] for k, actor in enumerate((actor0, actor1))]
    assert torch.equal(actions, torch.stack(own))


def test_reading_keys_feeds_the_module_another_entry() -> None:
    _, obs, act = _specs()
    actor = make_deterministic_actor(obs, act, in_keys=["observation"], num_cells=[8])
    acting = ReadingKeys(actor, {"observation": "other"})
    td = TensorDict({"other": torch.randn(4, 2)}, batch_size=[4])
    with torch.no_grad():
        out = acting(td.clone())["action"]
        want = actor(TensorDict({"observation": td["other"]}, batch_size=[4]))["action"]
    assert acting.in_keys == ["other"] and torch.equal(out, want)


def test_the_loss_is_a_config_choice_validated_up_front(tmp_path) -> None:
    cfg = compose(tiny("oscar", "mountaincar", tmp_path, "algo/loss=td3"))
    validate(cfg)
    assert cfg.algo.loss.name == "td3"
    assert cfg.algo.loss.networks.actor_network.num_cells == [32, 32]
    assert compose(tiny("sac", "mountaincar", tmp_path)).algo.loss.name == "sac"
    bad = [("algo.loss.module._target_=ppo", "algo.loss.module._target_='ppo'")]
    for override, message in [
        *bad,
        ("precision=bf16", "precision"),
        ("algo.loss.every.loss_actor=0", "every"),
    ]:
        with pytest.raises(ConfigError, match=message):
            validate(compose(tiny("oscar", "mountaincar", tmp_path, "algo/loss=td3", override)))


@pytest.mark.integration
def test_oscar_trains_with_td3_for_k_seeds_and_resumes_exactly(tmp_path) -> None:
    extra = ("algo/loss=td3", "seed=[0,1]", "episodes=3", "checkpoint_every=1")
    straight = run(compose(tiny("oscar", "mountaincar", tmp_path / "straight", *extra)))
    assert all(s.last_metrics["loss/updates"] == 18 for s in straight)  # 3 phases x 6 steps
    assert all(
        "loss/actor" in s.last_metrics and "critic/q_real" in s.last_metrics for s in straight
    )
    cut = tiny("oscar", "mountaincar", tmp_path / "cut", *extra)
    run(compose([*cut, "episodes=2"]))
    resumed = run(compose([*cut, "resume=auto"]))
    for one, two in zip(straight, resumed, strict=True):
        assert two.returns == one.returns[2:]
    saved = OmegaConf.load(tmp_path / "straight" / "seed0" / "config.yaml")
    assert saved.algo.loss.name == "td3"  # the run's config names its loss
    rows = read_run(tmp_path / "cut" / "seed1")[1]
    assert [r["return"] for r in rows] == pytest.approx(straight[1].returns)


def test_a_run_config_from_before_the_added_keys_still_resumes(tmp_path) -> None:
    cfg = compose(tiny("oscar", "mountaincar", tmp_path))
    saved = OmegaConf.to_container(run_config(cfg))
    del saved["algo"]["loss"]  # what config.yaml held before algo/loss, algo.model and
    del saved["algo"]["model"]  # the env's task and factory targets existed
    saved["env"].pop("task", None)
    saved["env"].pop("make", None)
    OmegaConf.save(OmegaConf.create(saved), tmp_path / "config.yaml")
    check_same_run(tmp_path / "config.yaml", cfg)  # the default loss is how it trained
    saved["algo"]["loss"] = {"name": "sac", "stacked": True}  # before the loss was a node
    OmegaConf.save(OmegaConf.create(saved), tmp_path / "config.yaml")
    check_same_run(tmp_path / "config.yaml", cfg)
    with pytest.raises(ConfigError, match="algo.loss.name: 'sac' -> 'td3'"):
        check_same_run(
            tmp_path / "config.yaml",
            compose([*tiny("oscar", "mountaincar", tmp_path), "algo/loss=td3"]),
        )


def test_a_run_config_from_before_a_rename_resumes_under_the_new_name(tmp_path) -> None:
    """``on_limits`` was the boolean ``limits_terminate``: a run saved with the old key resumes
    with the value it maps to and with no other (config_history, shared with oscar-plot --by)."""
    cfg = compose([*tiny("oscar", "mountaincar", tmp_path), "algo.model_env.on_limits=terminate"])
    saved = OmegaConf.to_container(run_config(cfg))
    del saved["algo"]["model_env"]["on_limits"]
    saved["algo"]["model_env"]["limits_terminate"] = True
    del saved["comparison"]  # and from before the comparison group: the paper's settings
    OmegaConf.save(OmegaConf.create(saved), tmp_path / "config.yaml")
    check_same_run(tmp_path / "config.yaml", cfg)
    other = compose([*tiny("oscar", "mountaincar", tmp_path), "algo.model_env.on_limits=truncate"])
    with pytest.raises(ConfigError, match="on_limits: 'terminate' -> 'truncate'"):
        check_same_run(tmp_path / "config.yaml", other)
    fair = compose(
        [
            *tiny("oscar", "mountaincar", tmp_path),
            "comparison=like_for_like",
            "algo.model_env.on_limits=terminate",
        ]
    )
    with pytest.raises(ConfigError, match="comparison: 'paper' -> 'like_for_like'"):
        check_same_run(tmp_path / "config.yaml", fair)


def test_the_stacked_sac_learner_meets_the_protocol() -> None:
    _, obs, act = _specs()
    learner = SACLearner(
        [make_actor(obs, act, in_keys=["observation"], num_cells=[8])],
        [make_critic(obs, act, in_keys=["observation"], num_cells=[8])],
    )
    assert isinstance(learner, Learner) and learner.device == torch.device("cpu")
