# @package _global_
# OSCAR on dm_control cartpole/balance (beyond the paper): Swing-up's settings (the same
# cart-pole, library and reward; DESIGN.md §2), since nothing is known for balance itself:
# lambda = 0.01, b = 256, N_m = 4000 per 1000-step episode, critic lr 1e-3, fixed entropy 0.2.
paper_settings: {env: cartpole_balance, algo: oscar}   # checked against env.name, algo.name
episodes: 50
algo:
  ball:
    scale: 0.01
  imagined_batch: 256
  imagined_steps: 4000
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: true
    alpha_init: 0.2
