seed: 1
episodes: 20
device: cpu
threads: 1
precision: fp32
compile: false
run_dir: /work/runs13/mountaincar_ratio32/seed1
resume: auto
checkpoint_every: 1
progress: false
stop_at_return: null
env:
  name: mountaincar
  max_steps: 999
  noise:
    family: none
    scale: 0.0
    seed: 1
algo:
  name: dreamerv3
  model_in_state: false
  warmup_episodes: 1
  eval_every: 5
  eval_episodes: 1
  real_buffer_size: 1000000
  train_ratio: 32
  batch_size: 16
  batch_length: 64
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
    horizon: 333.0
    lmbda: 0.95
    entropy: 0.0003
    return_norm_rate: 0.01
    return_norm_low: 0.05
    return_norm_high: 0.95
    return_norm_limit: 1.0
    slow_critic_rate: 0.02
    slow_critic_regularization: 1.0
    replay_value_scale: 0.3
    min_std: 0.1
    max_std: 1.0
    lr: 4.0e-05
    agc: 0.3
    eps: 1.0e-20
    warmup: 1000
logger:
  _target_: torchrl.record.loggers.csv.CSVLogger
  _partial_: true
paper_settings:
  env: mountaincar
  algo: dreamerv3
