# gymnasium Pendulum-v1 (beyond the paper); state (cos, sin, theta_dot), torque in [-2, 2];
# 35-term cubic polynomial library. Task and env are named by _target_, as a user's own system
# is (docs/own_system.md): nothing in the package knows this name.
name: pendulum
max_steps: 200             # gymnasium's TimeLimit of Pendulum-v1
task:
  _target_: torchrl_oscar.tasks.pendulum.pendulum_task
make:
  _target_: torchrl_oscar.envs.make_gym_env
  _partial_: true
  env_id: Pendulum-v1
