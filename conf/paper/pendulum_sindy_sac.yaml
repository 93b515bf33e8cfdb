# @package _global_
# SINDy-SAC on Pendulum-v1 (beyond the paper): OSCAR's imagined budget and SAC settings
# (pendulum_oscar.yaml), the single centre model.
paper_settings: {env: pendulum, algo: sindy_sac}   # checked against env.name, algo.name
episodes: 50
algo:
  imagined_batch: 256
  imagined_steps: 1000
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: false
    alpha_init: 1.0
  model_env:
    clamp_physics: true
