# @package _global_
# The paper's settings for sac on swingup (DESIGN.md §2; paper §4.1, App. D).
paper_settings: {env: swingup, algo: sac}   # checked against env.name, algo.name
episodes: 300
algo:
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: true
    alpha_init: 0.2
