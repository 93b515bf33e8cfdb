seed: 9
episodes: 200
device: cpu
threads: 1
precision: fp32
compile: false
run_dir: multirun/fig1b_like_for_like/sindy_sac_seeds0-9/seed9
resume: auto
checkpoint_every: 1
progress: false
stop_at_return: null
stop_when_held: null
held_return: null
env:
  name: acrobot
  max_steps: 500
  task:
    _target_: torchrl_oscar.tasks.get_task
    name: acrobot
  make:
    _target_: torchrl_oscar.envs.make_env
    _partial_: true
    name: acrobot
  noise:
    family: none
    scale: 0.0
    seed: 9
algo:
  loss:
    name: sac
    stacked: true
  name: sindy_sac
  model: center
  model_in_state: false
  warmup_episodes: 1
  freeze_model_after: null
  imagined_batch: 256
  imagined_steps: null
  imagined_steps_per_real_step: 0.5
  eval_every: 5
  eval_episodes: 1
  batch_size: 256
  updates_per_real_step: 0
  real_buffer_size: 1000000
  imagined_buffer_size: 1000000
  ball:
    ridge: 0.001
  library: null
  sindy:
    _target_: torchrl_oscar.SINDyDynamics
    _partial_: true
    n_models: 20
    threshold: 0.001
    ridge: 0.001
    aggregation: median
    fitter: gram
    bagging: poisson
  sampler:
    _target_: torchrl_oscar.ModelSampler
    _partial_: true
    mode: center
  model_env:
    resample: step
    acting_model: false
    on_limits: terminate
    clamp_physics: false
  network:
    actor:
      _target_: torchrl_oscar.agents.make_actor
      _partial_: true
      num_cells:
      - 256
      - 256
      layer_norm: true
      log_std_bounds:
      - -5.0
      - 2.0
    critic:
      _target_: torchrl_oscar.agents.make_critic
      _partial_: true
      num_cells:
      - 256
      - 256
      layer_norm: true
  sac:
    gamma: 0.99
    tau: 0.05
    actor_lr: 0.0003
    critic_lr: 0.0003
    alpha_lr: 0.0003
    alpha_init: 1.0
    fixed_alpha: false
    loss_function: l2
logger:
  _target_: torchrl.record.loggers.csv.CSVLogger
  _partial_: true
paper_settings:
  env: acrobot
  algo: sindy_sac
comparison: like_for_like
