# @package _global_
# The paper's settings for sindy_sac on acrobot (DESIGN.md §2; paper §4.1, App. D).
paper_settings: {env: acrobot, algo: sindy_sac}   # checked against env.name, algo.name
episodes: 200
algo:
  imagined_batch: 256
  imagined_steps: null
  imagined_steps_per_real_step: 0.5
  sac:
    critic_lr: 3.0e-4
    fixed_alpha: false
    alpha_init: 1.0
