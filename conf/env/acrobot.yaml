# Acrobot with a continuous torque in [-1, 1] (torchrl_oscar/AcrobotContinuous-v0); 55 terms.
name: acrobot
max_steps: 500
task:                      # the dynamics record (torchrl_oscar.tasks.Task), built by _target_
  _target_: torchrl_oscar.tasks.get_task
  name: ${..name}
make:                      # the real env factory, called with seed, max_steps, device, noise
  _target_: torchrl_oscar.envs.make_env
  _partial_: true
  name: ${..name}
noise:                     # transition noise s' = f(s, a) + η (torchrl_oscar/envs/noise.py)
  family: none             # none | gaussian | uniform | laplace | student_t | mixture (unit variance)
  scale: 0.0               # std of η per state dim, in units of its typical one-step change
  seed: ${seed}            # seed of the noise generator (the eval env uses seed + 10000)
