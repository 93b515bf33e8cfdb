seed: 9
episodes: 40
device: cpu
threads: 1
precision: fp32
compile: false
run_dir: multirun/acrobot_factors/no_layernorm/oscar_seeds0-9/seed9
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
    module:
      _partial_: true
      actor_network: null
      qvalue_network: null
      value_network: null
      discrete: false
      action_space: null
      num_actions: null
      num_qvalue_nets: 2
      loss_function: l2
      alpha_init: 1.0
      min_alpha: null
      max_alpha: null
      action_spec: null
      fixed_alpha: false
      target_entropy: auto
      target_entropy_weight: 0.98
      delay_actor: false
      delay_qvalue: true
      delay_value: true
      gamma: 0.99
      priority_key: null
      separate_losses: false
      reduction: null
      skip_done_states: false
      deactivate_vmap: false
      use_prioritized_weights: auto
      scalar_output_mode: null
      _target_: torchrl.trainers.algorithms.configs.objectives._make_sac_loss
    name: sac
    loss_class: torchrl.objectives.SACLoss
    stacked: true
    networks:
      actor_network:
        _target_: torchrl_oscar.agents.make_actor
        _partial_: true
        num_cells:
        - 256
        - 256
        layer_norm: false
        log_std_bounds:
        - -5.0
        - 2.0
      qvalue_network:
        _target_: torchrl_oscar.agents.make_critic
        _partial_: true
        num_cells:
        - 256
        - 256
        layer_norm: false
    target_updater:
      _target_: torchrl.objectives.SoftUpdate
      _partial_: true
      tau: 0.05
    exploration: null
    optimizer:
      _target_: torch.optim.Adam
      _partial_: true
    lr:
      actor: 0.0003
      qvalue: 0.0003
      alpha: 0.0003
    every: {}
  name: oscar
  model: ensemble
  model_in_state: true
  warmup_episodes: 1
  freeze_model_after: null
  imagined_batch: 256
  imagined_steps: null
  imagined_steps_per_real_step: 0.5
  imagined_buffer_size: 0
  real_fraction: 0.0
  eval_every: 5
  eval_episodes: 1
  updates_per_real_step: 0
  real_buffer_size: 1000000
  ball:
    scale: 1.0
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
    mode: thompson
    null_space: drop
  model_env:
    resample: step
    acting_model: true
    on_limits: terminate
    clamp_physics: false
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
  algo: oscar
comparison: paper
