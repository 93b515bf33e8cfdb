# @package _global_
# SAC on dm_control cartpole/balance (beyond the paper): Swing-up's SAC settings.
paper_settings: {env: cartpole_balance, algo: sac}   # checked against env.name, algo.name
episodes: 50
algo:
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: true
    alpha_init: 0.2
