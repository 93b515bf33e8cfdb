# SAC: TorchRL's SACLoss (clipped double Q, tuned or fixed alpha) from TorchRL's own SACLossConfig
# (conf group torchrl_loss, torchrl_oscar.training.loss_configs); settings from algo.sac.
# A loss node: `module` the loss (partial: the networks are passed in), `networks` the loss's
# network arguments (each called with the env's specs and the networks' input keys),
# `target_updater` (null: none), `exploration` (null: act with the actor), `optimizer` and `lr`
# (one learning rate per parameter group of the loss: <name>_network_params, log_alpha),
# `every` (loss term -> train it every n-th update only).
defaults:
  - /torchrl_loss@module: sac
  - _self_

name: sac
loss_class: torchrl.objectives.SACLoss   # what `module` builds (checked when it is built)
stacked: true   # true: the K-seed stacked SACLearner (fast, equal to SACLoss; the default; it
                # reads algo.sac and algo.network); false: `module` through LossLearner
module:
  _partial_: true
  num_qvalue_nets: 2
  loss_function: ${...sac.loss_function}
  alpha_init: ${...sac.alpha_init}
  fixed_alpha: ${...sac.fixed_alpha}
  gamma: ${...sac.gamma}
networks:
  actor_network: ${...network.actor}
  qvalue_network: ${...network.critic}
target_updater:
  _target_: torchrl.objectives.SoftUpdate
  _partial_: true
  tau: ${...sac.tau}
exploration: null
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
lr:
  actor: ${...sac.actor_lr}
  qvalue: ${...sac.critic_lr}
  alpha: ${...sac.alpha_lr}
every: {}
