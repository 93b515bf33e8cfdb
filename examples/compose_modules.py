"""Compose OSCAR's modules in a plain TorchRL pipeline (no Hydra, no training loop).

Collects random MountainCarContinuous episodes through TorchRL, fits E-SINDy, feeds the
confidence ball with the model's predictions (Algorithm 2, lines 3–7), rolls out the imagined
environment with Thompson-sampled models and runs one SAC update on the imagined batch.

Run: ``python examples/compose_modules.py``
"""

from __future__ import annotations

import warnings

import torch

warnings.filterwarnings("ignore", category=DeprecationWarning)

from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402

from torchrl_oscar import (  # noqa: E402
    BallCenterTransform,
    ConfidenceBall,
    ModelSampler,
    OscarModelEnv,
    SINDyDynamics,
    get_task,
    make_env,
)
from torchrl_oscar.agents import SACLearner, make_actor, make_critic, with_in_keys  # noqa: E402
from torchrl_oscar.envs import ReplayBufferStartStates  # noqa: E402


def main() -> None:
    torch.manual_seed(0)
    task = get_task("mountaincar")
    env = make_env("mountaincar", seed=0)
    data = torch.cat([env.rollout(999, break_when_any_done=True) for _ in range(2)])
    obs, action, next_obs = data["observation"], data["action"], data["next", "observation"]
    real = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000))
    real.extend(data)
    print(f"collected {len(real)} real transitions with a random policy")

    library = task.library  # 28 columns: polynomial (deg 2) + Fourier (3) on (x, ẋ, a)
    sindy = SINDyDynamics(library, n_states=2, input_names=["x", "v", "a"], seed=0)
    sindy.fit(obs, action, next_obs)
    print("discovered equations:")
    for line in sindy.equations(precision=4):
        print("   ", line)
    err = (sindy.predict(obs, action) - next_obs).pow(2).mean(0)
    persistence = (obs - next_obs).pow(2).mean(0)
    print(f"one-step MSE / (next = current) MSE per state: {(err / persistence).tolist()}")

    ball = ConfidenceBall(n_features=library.n_features, n_states=2, ridge=1e-3)
    ball.update(library(torch.cat([obs, action], -1).double()), sindy.predict(obs, action))
    print(f"ball: {int(ball.count)} points, log det of its shape {ball.shape_logdet():.1f}")

    model_env = OscarModelEnv(
        task, ModelSampler(ball, scale=0.1, seed=0), ReplayBufferStartStates(real), batch_size=512
    )
    # The networks read the extended state s ‖ vec(W); the real env gets W = Ŵ by a transform.
    real_env = make_env("mountaincar", seed=1).append_transform(BallCenterTransform(ball))
    spec, action_spec = real_env.observation_spec_unbatched, real_env.action_spec_unbatched
    actor = make_actor(spec, action_spec, in_keys=["observation", "W"])
    critic = make_critic(spec, action_spec, in_keys=["observation", "W"])
    acting = with_in_keys(actor, ["observation", "W_acting"])  # acts on a different model m′

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        rollout = model_env.rollout(20, acting, break_when_any_done=False)
    done = rollout["next", "done"].float().mean()
    print(f"imagined rollout {tuple(rollout.batch_size)}: done fraction {float(done):.3f}")

    # one learner trains K seeds' actors and critics at once; here K = 1, so the batch gets
    # a leading seed dim of 1
    learner = SACLearner([actor], [critic], critic_lr=1e-3)
    learner.update(rollout[:, -1].unsqueeze(0))
    (losses,) = learner.pop_metrics()
    print("one SAC update on the last imagined batch:", {k: round(v, 4) for k, v in losses.items()})


if __name__ == "__main__":
    main()
