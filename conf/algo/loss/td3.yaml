# TD3: TorchRL's TD3Loss (twin critics, target policy smoothing) from TorchRL's TD3LossConfig, a
# deterministic actor with Gaussian exploration noise, the actor and the targets every 2nd
# update. gamma, tau, learning rates and loss_function from algo.sac; its alpha keys are unused.
# With seed=[...] the K seeds are trained one after another in the process. (The node's parts:
# conf/algo/loss/sac.yaml.)
defaults:
  - /torchrl_loss@module: td3
  - _self_

name: td3
loss_class: torchrl.objectives.TD3Loss   # what `module` builds (checked when it is built)
stacked: false
module:
  _partial_: true
  num_qvalue_nets: 2
  policy_noise: 0.2        # std of the target-policy smoothing noise
  noise_clip: 0.5          # its clip
  loss_function: ${...sac.loss_function}
  delay_actor: true
  delay_qvalue: true
  gamma: ${...sac.gamma}
networks:
  actor_network:           # deterministic, tanh into the action bounds
    _target_: torchrl_oscar.agents.make_deterministic_actor
    _partial_: true
    num_cells: ${....network.actor.num_cells}
    layer_norm: ${....network.actor.layer_norm}
  qvalue_network: ${...network.critic}
target_updater:
  _target_: torchrl.objectives.SoftUpdate
  _partial_: true
  tau: ${...sac.tau}
exploration:               # Gaussian noise on the action when acting (collection, imagination)
  _target_: torchrl_oscar.agents.with_exploration_noise
  _partial_: true
  sigma: 0.1
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
lr:
  actor: ${...sac.actor_lr}
  qvalue: ${...sac.critic_lr}
every:
  loss_actor: 2            # TD3's delayed actor (the targets follow the slowest term)
