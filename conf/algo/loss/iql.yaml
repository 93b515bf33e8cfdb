# IQL: TorchRL's IQLLoss from TorchRL's IQLLossConfig, online on the imagined batches: a
# stochastic actor (advantage-weighted), twin critics Q(s, a) and a state-value network V(s)
# fitted by expectile regression. gamma, tau, learning rates from algo.sac (V at the critics'
# rate); its alpha keys are unused. (The node's parts: conf/algo/loss/sac.yaml.)
defaults:
  - /torchrl_loss@module: iql
  - _self_

name: iql
loss_class: torchrl.objectives.IQLLoss   # what `module` builds (checked when it is built)
stacked: false
module:
  _partial_: true
  num_qvalue_nets: 2
  loss_function: ${...sac.loss_function}
  temperature: 3.0         # inverse temperature of the advantage weights (IQL's paper: 3 on locomotion)
  expectile: 0.7           # the value net's expectile (IQL's paper: 0.7 on locomotion)
  gamma: ${...sac.gamma}
networks:
  actor_network: ${...network.actor}
  qvalue_network: ${...network.critic}
  value_network:
    _target_: torchrl_oscar.agents.make_value_critic
    _partial_: true
    num_cells: ${....network.critic.num_cells}
    layer_norm: ${....network.critic.layer_norm}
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
  value: ${...sac.critic_lr}
every: {}
