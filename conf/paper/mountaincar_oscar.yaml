# @package _global_
# The paper's settings for oscar on mountaincar (DESIGN.md §2; paper §4.1, App. D).
paper_settings: {env: mountaincar, algo: oscar}   # checked against env.name, algo.name
episodes: 100
algo:
  sindy:
    aggregation: mean        # median is unstable on policy data here (docs/sindy_fitters.md)
  ball:
    scale: 0.1
  imagined_batch: 512
  imagined_steps: 5000
  sac:
    critic_lr: 1.0e-3
    fixed_alpha: false
    alpha_init: 1.0
  model_env:
    # The real car stops at the left wall (x = -1.2) and its speed is clipped to 0.07; with the
    # same clipping in imagination a pumping trajectory can reach the goal. With Table 1 read
    # literally (clamp_physics=false) every such trajectory ends at the wall and OSCAR settles
    # on the zero action (CHANGELOG; docs/mountaincar.md).
    clamp_physics: true
