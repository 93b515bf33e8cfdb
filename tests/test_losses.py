"""Any TorchRL loss from ``algo/loss=<name>``: every trainable tensor trained (or a refusal that
names it), the diagnostic critic read in eval mode, and the loss node validated up front."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.objectives import CrossQLoss, DDPGLoss, IQLLoss, SACLoss
from training_utils import load_script, tiny

from torchrl_oscar import make_env
from torchrl_oscar.agents import (
    LossLearner,
    loss_optimizers,
    loss_parameter_groups,
    make_actor,
    make_critic,
    make_deterministic_actor,
    make_value_critic,
)
from torchrl_oscar.envs.imagination import Imagination
from torchrl_oscar.envs.replay import REAL_KEYS
from torchrl_oscar.tasks import get_task
from torchrl_oscar.training import ConfigError, compose, validate
from torchrl_oscar.training.factories import make_seed_group

LOSSES = ("sac", "td3", "ddpg", "iql", "redq", "crossq")
CLASSES = {"ddpg": DDPGLoss, "iql": IQLLoss, "crossq": CrossQLoss}


def _specs():
    env = make_env("mountaincar", seed=0)
    return env.observation_spec_unbatched, env.action_spec_unbatched


def _trainable(loss) -> dict[str, torch.Tensor]:
    return {n: p.detach().clone() for n, p in loss.named_parameters() if p.requires_grad}


def _imagined_group(loss: str, tmp_path):
    """A seed group of OSCAR with ``loss`` on Acrobot whose ball has seen one real episode,
    and one imagined batch of its model env (real SINDy features, real sampled models)."""
    cfg = compose(
        tiny("oscar", "acrobot", tmp_path, f"algo/loss={loss}", "algo.loss.stacked=false")
    )
    validate(cfg)
    group = make_seed_group([cfg], get_task("acrobot"))
    seed = group.seeds[0]
    episode = seed.env.rollout(60, break_when_any_done=False)
    seed.real_buffer.extend(episode.select(*REAL_KEYS))
    model = seed.model
    features = model.library(torch.cat([episode["observation"], episode["action"]], -1).double())
    model.ball.update(features, episode["next", "observation"].double())
    imagination = Imagination(group.model_env, group.imagine_policy)
    batch, active = next(iter(imagination.batches([1])))
    return group, batch, active


@pytest.mark.integration  # builds real seed groups (envs, SINDy, ball) and trains
@pytest.mark.parametrize("name", ["ddpg", "iql", "crossq"])
def test_one_update_on_a_real_imagined_batch_changes_every_trainable_tensor(name, tmp_path) -> None:
    """DDPG's critic, IQL's value net and CrossQ's critics (no targets) are trained: after one
    update every trainable tensor of the loss differs from before."""
    group, batch, active = _imagined_group(name, tmp_path)
    learner = group.learner.seed(0)
    assert isinstance(learner.loss, CLASSES[name])
    before = _trainable(learner.loss)
    group.learner.update(batch, active=active)
    after = _trainable(learner.loss)
    unchanged = [n for n in before if torch.equal(before[n], after[n])]
    assert not unchanged, f"{name}: untrained after one update: {unchanged}"
    assert learner.q_values(0, batch[0]).shape == (batch.shape[1],)


@pytest.mark.integration  # builds a real seed group per loss
def test_every_loss_of_the_config_group_trains_all_its_parameter_groups(tmp_path) -> None:
    """Each ``algo/loss`` option builds its TorchRL loss with one optimiser per parameter
    group, and the run's config names the loss class."""
    for name in LOSSES:
        cfg = compose(
            tiny("oscar", "acrobot", tmp_path, f"algo/loss={name}", "algo.loss.stacked=false")
        )
        validate(cfg)
        learner = make_seed_group([cfg], get_task("acrobot")).learner.seed(0)
        assert f"{type(learner.loss).__module__}".startswith("torchrl.objectives")
        assert OmegaConf.select(cfg, "algo.loss.loss_class").endswith(type(learner.loss).__name__)
        groups = loss_parameter_groups(learner.loss)
        assert sorted(learner.optimizers) == sorted(f"loss_{g}" for g in groups), name
        assert (learner.target_updater is None) == (name == "crossq"), name


def test_a_loss_whose_parameters_are_not_all_trained_is_refused_by_name() -> None:
    obs, act = _specs()
    keys = ["observation"]
    ddpg = DDPGLoss(make_deterministic_actor(obs, act, keys), make_critic(obs, act, keys))
    with pytest.raises(ValueError, match=r"no learning rate for \['value'\]"):
        loss_optimizers(ddpg, {"actor": 1e-3, "qvalue": 1e-3})
    iql = IQLLoss(
        make_actor(obs, act, keys), make_critic(obs, act, keys), make_value_critic(obs, act, keys)
    )
    assert sorted(loss_parameter_groups(iql)) == ["actor", "qvalue", "value"]
    # a parameter outside every *_network_params group (a user's extra temperature, say)
    iql.extra = torch.nn.Parameter(torch.zeros(1))
    with pytest.raises(ValueError, match="extra"):
        loss_optimizers(iql, {"actor": 1e-3, "qvalue": 1e-3, "value": 1e-3})


def test_an_optimiser_for_a_term_the_loss_does_not_compute_is_refused() -> None:
    obs, act = _specs()
    keys = ["observation"]
    actor = make_actor(obs, act, keys, num_cells=[8])
    loss = SACLoss(actor, make_critic(obs, act, keys, num_cells=[8]), action_spec=act)
    loss.make_value_estimator(gamma=0.99)
    optimizers = loss_optimizers(loss, {"actor": 1e-3, "qvalue": 1e-3, "alpha": 1e-3})
    optimizers["loss_critic"] = optimizers.pop("loss_qvalue")  # misnamed: it would never step
    learner = LossLearner(loss, optimizers, policy=actor)
    batch = make_env("mountaincar", seed=0).rollout(8)
    with pytest.raises(ValueError, match="loss_critic"):
        learner.update(batch)


def test_the_diagnostic_critic_read_moves_no_batch_renorm_statistics() -> None:
    obs, act = _specs()
    keys = ["observation"]
    actor = make_actor(obs, act, keys, num_cells=[8])
    critic = make_critic(obs, act, keys, num_cells=[8], layer_norm=False, batch_renorm=True)
    loss = CrossQLoss(actor, critic, action_spec=act)
    loss.make_value_estimator(gamma=0.99)
    learner = LossLearner(
        loss, loss_optimizers(loss, {"actor": 1e-3, "qvalue": 1e-3, "alpha": 1e-3}), policy=actor
    )
    batch = make_env("mountaincar", seed=0).rollout(16)
    learner.update(batch)
    buffers = {n: b.clone() for n, b in loss.qvalue_network_params.items(True, True)}
    q = learner.q_values(0, batch)
    assert q.shape == (16,) and torch.isfinite(q).all()
    after = dict(loss.qvalue_network_params.items(True, True))
    assert all(torch.equal(buffers[n], after[n]) for n in buffers)
    assert loss.qvalue_network.training  # restored


def test_the_loss_node_is_validated_up_front(tmp_path) -> None:
    def check(*extra: str) -> None:
        validate(compose(tiny("oscar", "mountaincar", tmp_path, *extra)))

    check("algo/loss=ddpg")
    bad = [
        (("algo/loss=ddpg", "algo.loss.module._target_=no.such.loss"), "algo.loss.module._target_"),
        (("algo/loss=ddpg", "algo.loss.lr.value=0"), "algo.loss.lr.value"),
        (("algo/loss=td3", "algo.loss.every.loss_actor=0"), "algo.loss.every.loss_actor"),
        (("algo/loss=ddpg", "algo.loss.stacked=true"), "algo.loss.stacked"),
        (("algo/loss=ddpg", "precision=bf16"), "precision"),
        (("algo/loss=ddpg", "~algo.loss.networks.actor_network"), "algo.loss.networks"),
    ]
    for overrides, message in bad:
        with pytest.raises(ConfigError, match=message):
            check(*overrides)


@pytest.mark.integration  # trains a seconds-long OSCAR-TD3 run
def test_real_actions_reads_each_episodes_actions_from_the_run_checkpoint(tmp_path) -> None:
    """``scripts/real_actions.py`` (the saturation diagnostic of docs/components.md) splits
    the checkpoint's real actions by results.csv's lengths and reads the env's own bound."""
    from torchrl_oscar.results import read_run
    from torchrl_oscar.training import run

    script = load_script("real_actions")
    run(compose(tiny("oscar", "mountaincar", tmp_path, "algo/loss=td3", "episodes=2")))
    episodes, bound = script.episode_actions(tmp_path)
    lengths = [int(row["length"]) for row in read_run(tmp_path)[1]]
    assert [len(a) for a in episodes] == lengths and len(lengths) == 2
    assert bound == 1.0  # MountainCarContinuous: force in [-1, 1]
    assert all(a.abs().max() <= bound for a in episodes)
    assert episodes[0].std() > 0  # the actor plus exploration noise, not a constant
    lines = script.table([tmp_path]).split("\n")
    assert len(lines) == 3 and lines[2].count(" / ") == 2
