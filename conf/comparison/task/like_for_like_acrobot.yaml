# @package _global_
# OSCAR's Acrobot SAC settings that its baselines' presets do not share: tau = 0.05
# (conf/paper/acrobot_oscar.yaml; a documented deviation, docs/acrobot.md).
algo:
  sac:
    tau: 0.05
