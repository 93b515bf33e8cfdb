# dm_control cartpole/balance (beyond the paper): Swing-up's cart-pole started near upright;
# state (x, cos, sin, x_dot, theta_dot); 41 terms. Task and env named by _target_.
name: cartpole_balance
max_steps: 1000
task:
  _target_: torchrl_oscar.tasks.cartpole_balance.cartpole_balance_task
make:
  _target_: torchrl_oscar.envs.make_dm_control_env
  _partial_: true
  domain_name: cartpole
  task_name: balance
  observation_keys: [position, velocity]
