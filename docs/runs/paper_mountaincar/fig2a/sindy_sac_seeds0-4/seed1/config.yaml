seed: 1
episodes: 30
device: cpu
threads: 1
precision: fp32
compile: false
run_dir: /work/runs18/fig2a_mountaincar_curves/sindy_sac_seeds0-4/seed1
resume: auto
checkpoint_every: 1
progress: false
stop_at_return: null
stop_when_held: 10
held_return: 50
env:
  name: mountaincar
  max_steps: 999
  noise:
    family: none
    scale: 0.0
    seed: 1
algo:
  name: sindy_sac
  model_in_state: false
  warmup_episodes: 1
  freeze_model_after: null
  imagined_batch: 512
  imagined_steps: 5000
  imagined_steps_per_real_step: null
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
    aggregation: mean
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
    clamp_physics: true
  network:
    actor:
      _target_: torchrl_oscar.agents.make_actor
      _partial_: true
      num_cells:
      - 256
      - 256
      layer_norm: false
      log_std_bounds:
      - -5.0
      - 2.0
    critic:
      _target_: torchrl_oscar.agents.make_critic
      _partial_: true
      num_cells:
      - 256
      - 256
      layer_norm: false
  sac:
    gamma: 0.99
    tau: 0.005
    actor_lr: 0.0003
    critic_lr: 0.001
    alpha_lr: 0.0003
    alpha_init: 1.0
    fixed_alpha: false
    loss_function: l2
logger:
  _target_: torchrl.record.loggers.csv.CSVLogger
  _partial_: true
paper_settings:
  env: mountaincar
  algo: sindy_sac
