# DDPG: TorchRL's DDPGLoss from TorchRL's DDPGLossConfig: a deterministic actor and one critic
# Q(s, a) (DDPGLoss calls it the value network), Gaussian exploration noise, target actor and
# critic. gamma, tau, learning rates and loss_function from algo.sac; its alpha keys are unused.
# (The node's parts: conf/algo/loss/sac.yaml.)
defaults:
  - /torchrl_loss@module: ddpg
  - _self_

name: ddpg
loss_class: torchrl.objectives.DDPGLoss   # what `module` builds (checked when it is built)
stacked: false
module:
  _partial_: true
  loss_function: ${...sac.loss_function}
  delay_actor: true
  delay_value: true
  gamma: ${...sac.gamma}
networks:
  actor_network:
    _target_: torchrl_oscar.agents.make_deterministic_actor
    _partial_: true
    num_cells: ${....network.actor.num_cells}
    layer_norm: ${....network.actor.layer_norm}
  value_network: ${...network.critic}
target_updater:
  _target_: torchrl.objectives.SoftUpdate
  _partial_: true
  tau: ${...sac.tau}
exploration:
  _target_: torchrl_oscar.agents.with_exploration_noise
  _partial_: true
  sigma: 0.1
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
lr:
  actor: ${...sac.actor_lr}
  value: ${...sac.critic_lr}
every: {}
