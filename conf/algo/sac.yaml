# SAC: model-free, one update per real step from the real replay buffer (batch 256, no LayerNorm).
defaults:
  - loss: sac              # the loss: sac | td3 | ddpg | iql | redq | crossq (algo/loss=ddpg; conf/algo/loss)
  - _self_

name: sac
model: none                # ensemble | center | none | latent: model-free
model_in_state: false
warmup_episodes: 1
eval_every: 5
eval_episodes: 1
batch_size: 256            # replay batch of the updates during real episodes
updates_per_real_step: 1
real_buffer_size: 1000000
network:
  actor:
    _target_: torchrl_oscar.agents.make_actor
    _partial_: true
    num_cells: [256, 256]
    layer_norm: false
    log_std_bounds: [-5.0, 2.0]
  critic:
    _target_: torchrl_oscar.agents.make_critic
    _partial_: true
    num_cells: [256, 256]
    layer_norm: false
sac:
  gamma: 0.99
  tau: 0.005
  actor_lr: 3.0e-4
  critic_lr: 1.0e-3
  alpha_lr: 3.0e-4
  alpha_init: 1.0
  fixed_alpha: false
  loss_function: l2
