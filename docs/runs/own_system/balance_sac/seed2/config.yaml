seed: 2
episodes: 5
device: cpu
threads: 1
precision: fp32
compile: false
run_dir: /tmp/h4_runs/balance_sac/seed2
resume: null
checkpoint_every: 10
progress: false
stop_at_return: null
stop_when_held: null
held_return: null
env:
  name: cartpole_balance
  max_steps: 1000
  task:
    _target_: torchrl_oscar.tasks.cartpole_balance.cartpole_balance_task
  make:
    _target_: torchrl_oscar.envs.make_dm_control_env
    _partial_: true
    domain_name: cartpole
    task_name: balance
    observation_keys:
    - position
    - velocity
algo:
  loss:
    name: sac
    stacked: true
  name: sac
  model_in_state: false
  warmup_episodes: 1
  eval_every: 5
  eval_episodes: 3
  batch_size: 256
  updates_per_real_step: 1
  real_buffer_size: 1000000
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
    alpha_init: 0.2
    fixed_alpha: true
    loss_function: l2
logger:
  _target_: null
paper_settings:
  env: cartpole_balance
  algo: sac
