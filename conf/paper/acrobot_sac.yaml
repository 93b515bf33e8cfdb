# @package _global_
# The paper's settings for sac on acrobot (DESIGN.md §2; paper §4.1, App. D).
paper_settings: {env: acrobot, algo: sac}   # checked against env.name, algo.name
episodes: 200
algo:
  sac:
    critic_lr: 3.0e-4
    fixed_alpha: false
    alpha_init: 1.0
