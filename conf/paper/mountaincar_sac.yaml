# @package _global_
# The paper's settings for sac on mountaincar (DESIGN.md §2; paper §4.1, App. D).
paper_settings: {env: mountaincar, algo: sac}   # checked against env.name, algo.name
episodes: 100
algo:
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: false
    alpha_init: 1.0
