# REDQ: TorchRL's REDQLoss (config: torchrl_oscar.training.loss_configs.REDQLossConfig, TorchRL
# has none): SAC with an ensemble of 10 critics, each target the minimum over 2 of them drawn at
# random. gamma, tau, learning rates and alpha settings from algo.sac. REDQ's paper also takes
# 20 updates per step; here the Dyna budget (algo.imagined_steps*) sets the updates.
# (The node's parts: conf/algo/loss/sac.yaml.)
defaults:
  - /torchrl_loss@module: redq
  - _self_

name: redq
loss_class: torchrl.objectives.REDQLoss   # what `module` builds (checked when it is built)
stacked: false
module:
  _partial_: true
  num_qvalue_nets: 10
  sub_sample_len: 2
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
