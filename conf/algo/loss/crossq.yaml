# CrossQ: TorchRL's CrossQLoss (config: torchrl_oscar.training.loss_configs.CrossQLossConfig,
# TorchRL has none): SAC with no target networks, on critics with batch renormalisation after
# each hidden layer (in place of LayerNorm). gamma, learning rates and alpha settings from
# algo.sac; tau is unused (no targets). (The node's parts: conf/algo/loss/sac.yaml.)
defaults:
  - /torchrl_loss@module: crossq
  - _self_

name: crossq
loss_class: torchrl.objectives.CrossQLoss   # what `module` builds (checked when it is built)
stacked: false
module:
  _partial_: true
  num_qvalue_nets: 2
  loss_function: ${...sac.loss_function}
  alpha_init: ${...sac.alpha_init}
  fixed_alpha: ${...sac.fixed_alpha}
  gamma: ${...sac.gamma}
networks:
  actor_network: ${...network.actor}
  qvalue_network:
    _target_: torchrl_oscar.agents.make_critic
    _partial_: true
    num_cells: ${....network.critic.num_cells}
    layer_norm: false
    batch_renorm: true
target_updater: null       # CrossQ has no target networks
exploration: null
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
lr:
  actor: ${...sac.actor_lr}
  qvalue: ${...sac.critic_lr}
  alpha: ${...sac.alpha_lr}
every: {}
