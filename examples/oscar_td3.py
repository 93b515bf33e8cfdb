"""OSCAR's model with TorchRL's ``TD3Loss``, composed by hand (no Hydra, no training loop).

A random MountainCarContinuous episode; OSCAR's model learner fits SINDy and feeds the
confidence ball with the model's predictions; the imagined environment samples a model per
row from the ball; a TD3 learner (TorchRL's ``TD3Loss`` + ``SoftUpdate`` behind our
``LossLearner``) trains on the imagined batches as they come (Dyna-style, Algorithm 2 with
TD3 in place of SAC); the deterministic policy is then evaluated on the real env, where it
reads the ball's centre ``Ŵ``. The training loop does the same with ``oscar-train
algo/loss=td3``.

Run: ``python examples/oscar_td3.py [imagined_steps]`` (from any folder).
"""

from __future__ import annotations

import sys
import warnings

import torch

warnings.filterwarnings("ignore", category=DeprecationWarning)

from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402
from torchrl.objectives import SoftUpdate, TD3Loss  # noqa: E402

from torchrl_oscar import (  # noqa: E402
    BallCenterTransform,
    ConfidenceBall,
    ModelSampler,
    OscarModelEnv,
    SINDyDynamics,
    get_task,
    make_env,
)
from torchrl_oscar.agents import (  # noqa: E402
    LossLearner,
    loss_optimizers,
    make_critic,
    make_deterministic_actor,
    with_exploration_noise,
)
from torchrl_oscar.envs import Imagination, ReplayBufferStartStates  # noqa: E402
from torchrl_oscar.modules import SINDyBallLearner  # noqa: E402


def main(imagined_steps: int = 300) -> float:
    torch.manual_seed(0)
    task = get_task("mountaincar")
    env = make_env("mountaincar", seed=0)
    real = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000))
    episode = env.rollout(999, break_when_any_done=True)  # one random warm-up episode
    real.extend(episode)

    library = task.library
    model = SINDyBallLearner(
        library,
        SINDyDynamics(library, n_states=task.obs_dim, seed=0),
        ConfidenceBall(library.n_features, task.obs_dim),
    )
    model.observe(0, episode, real)  # the first fit, and the ball fed with its predictions
    print(f"SINDy fitted on {len(real)} real transitions: {model.metrics()}")

    model_env = OscarModelEnv(
        task, ModelSampler(model.ball, scale=0.1, seed=0), ReplayBufferStartStates(real), 256
    )
    # the networks read s ‖ vec(W); in the real env a transform writes W = Ŵ
    real_env = make_env("mountaincar", seed=1).append_transform(BallCenterTransform(model.ball))
    spec, action_spec = real_env.observation_spec_unbatched, real_env.action_spec_unbatched
    actor = make_deterministic_actor(spec, action_spec, in_keys=["observation", "W"])
    critic = make_critic(spec, action_spec, in_keys=["observation", "W"])
    loss = TD3Loss(actor, critic, action_spec=action_spec, loss_function="l2")
    loss.make_value_estimator(gamma=0.99)
    learner = LossLearner(
        loss,
        loss_optimizers(loss, {"actor": 3e-4, "qvalue": 1e-3}),
        policy=with_exploration_noise(actor, action_spec, sigma=0.1),
        target_updater=SoftUpdate(loss, tau=0.005),
        every={"loss_actor": 2},  # TD3's delayed actor and target updates
    )
    # act on a different sampled model m′ than the one that steps the state (Algorithm 2)
    imagination = Imagination(model_env, learner.policy(["observation", "W_acting"]))
    for batch, active in imagination.batches([imagined_steps]):
        learner.update(batch, active=active)
    (losses,) = learner.pop_metrics()
    print(f"{learner.n_updates} TD3 updates on imagined batches:", _rounded(losses))
    print("imagined rollouts:", _rounded(imagination.metrics[0]))

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = real_env.rollout(999, actor, break_when_any_done=True)
    evaluation = float(rollout["next", "reward"].sum())
    print(f"real evaluation episode: return {evaluation:.2f} in {rollout.shape[0]} steps")
    return evaluation


def _rounded(metrics: dict[str, float]) -> dict[str, float]:
    return {k: round(v, 4) for k, v in metrics.items()}


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
