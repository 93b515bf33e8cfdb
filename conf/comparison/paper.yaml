# @package _global_
# The paper's settings (the default): each algorithm runs with its own preset
# (conf/paper/<env>_<algo>.yaml). OSCAR's SAC networks have LayerNorm, SAC's and SINDy-SAC's have
# none (paper §4; the authors' code builds OSCAR on SACNorm, the baselines on plain SAC), and on
# Acrobot OSCAR runs at tau = 0.05, its baselines at 0.005. Not like-for-like (DESIGN §2c).
comparison: paper
