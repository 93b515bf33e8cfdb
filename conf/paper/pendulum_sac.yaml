# @package _global_
# SAC on Pendulum-v1 (beyond the paper): the SAC settings OSCAR gets (pendulum_oscar.yaml).
paper_settings: {env: pendulum, algo: sac}   # checked against env.name, algo.name
episodes: 50
algo:
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: false
    alpha_init: 1.0
