# DreamerV3 (Hafner et al., 2023), the paper's third baseline, from TorchRL's V3 components
# (torchrl_oscar/agents/dreamer.py; docs/dreamerv3.md). algo.dreamer holds DreamerV3Settings:
# the reference's proprioceptive preset (size1m) with the paper's learning rate 4e-5.
name: dreamerv3
model: latent              # ensemble | center | none | latent: DreamerV3's latent world model (its own loop)
model_in_state: false
warmup_episodes: 1         # uniform random actions first (they fill the replay)
eval_every: 5
eval_episodes: 1
real_buffer_size: 1000000
train_ratio: 256           # replayed steps per real step: updates = steps x 256 / (16 x 64)
batch_size: 16             # sequences per update
batch_length: 64           # steps per sequence
dreamer:
  deter: 512
  hidden: 64
  stoch: 32
  classes: 4
  blocks: 8
  layers: 3
  unimix: 0.01
  free_nats: 1.0
  dyn_scale: 1.0
  rep_scale: 0.1
  reward_bins: 255
  imagination_horizon: 15
  horizon: 333.0           # continuation target 1 - 1/333: the paper's gamma = 0.997
  lmbda: 0.95
  entropy: 3.0e-4
  return_norm_rate: 0.01
  return_norm_low: 0.05
  return_norm_high: 0.95
  return_norm_limit: 1.0
  slow_critic_rate: 0.02
  slow_critic_regularization: 1.0
  replay_value_scale: 0.3
  min_std: 0.1
  max_std: 1.0
  lr: 4.0e-5               # the paper's (Appendix D)
  agc: 0.3
  eps: 1.0e-20
  warmup: 1000
