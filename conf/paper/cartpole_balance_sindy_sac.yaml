# @package _global_
# SINDy-SAC on dm_control cartpole/balance (beyond the paper): Swing-up's settings.
paper_settings: {env: cartpole_balance, algo: sindy_sac}   # checked against env.name, algo.name
episodes: 50
algo:
  imagined_batch: 256
  imagined_steps: 4000
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: true
    alpha_init: 0.2
