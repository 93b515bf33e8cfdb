# @package _global_
# The paper's settings for sindy_sac on swingup (DESIGN.md §2; paper §4.1, App. D).
paper_settings: {env: swingup, algo: sindy_sac}   # checked against env.name, algo.name
episodes: 300
algo:
  imagined_batch: 256
  imagined_steps: 4000
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: true
    alpha_init: 0.2
