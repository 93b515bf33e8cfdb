# @package _global_
# DreamerV3 on Pendulum-v1 (beyond the paper): DreamerV3's own configuration, as for the
# paper's tasks (docs/dreamerv3.md). Composes and builds; never trained here. Note that the
# Dreamer agent clips its actions to [-1, 1], half of Pendulum's torque range [-2, 2].
paper_settings: {env: pendulum, algo: dreamerv3}   # checked against env.name, algo.name
episodes: 50
