# @package _global_
# OSCAR on Pendulum-v1 (beyond the paper: no setting of theirs exists). Chosen, not tuned:
# - lambda = 0.1 (MountainCar's): a smooth, low-dimensional system captured almost exactly by
#   its library (docs/own_system.md), like MountainCar's;
# - N_m = 1000 imagined steps per real episode = 5 x its 200 steps (MountainCar's 5 x 1000 for
#   999 steps), b = 256 (Acrobot's and Swing-up's);
# - critic lr 1e-3 and an auto-tuned entropy (MountainCar's);
# - clamp_physics: the real env clips |theta_dot| to 8, as MountainCar clips its speed.
paper_settings: {env: pendulum, algo: oscar}   # checked against env.name, algo.name
episodes: 50
algo:
  ball:
    scale: 0.1
  imagined_batch: 256
  imagined_steps: 1000
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: false
    alpha_init: 1.0
  model_env:
    clamp_physics: true
