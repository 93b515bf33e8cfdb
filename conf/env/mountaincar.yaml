# gymnasium MountainCarContinuous-v0; state (x, x_dot); 28-term polynomial + Fourier library.
name: mountaincar
max_steps: 999             # episode-length cap (the paper: 999, ends at the goal)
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
