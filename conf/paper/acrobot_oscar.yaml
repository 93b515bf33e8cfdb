# @package _global_
# The paper's settings for oscar on acrobot (DESIGN.md §2; paper §4.1, App. D), and two
# documented deviations that stop the Acrobot collapse (docs/acrobot.md): with the paper's and
# the authors' settings OSCAR reaches the goal and forgets it 10-15 episodes later on every
# seed (0 of 60 evaluation episodes reach the goal at episode 100, seeds 0-2); with both
# deviations, 59 of 60 do. Either alone still collapses.
paper_settings: {env: acrobot, algo: oscar}   # checked against env.name, algo.name
episodes: 200
algo:
  ball:
    scale: 1.0
  imagined_batch: 256
  imagined_steps: null
  imagined_steps_per_real_step: 0.5
  sampler:
    null_space: drop       # deviation: no ball noise along the 3 unexcited directions (keep: the paper)
  sac:
    critic_lr: 3.0e-4
    fixed_alpha: false
    alpha_init: 1.0
    tau: 0.05              # deviation: the authors' code uses 0.005 (the paper states none)
