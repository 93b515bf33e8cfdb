# @package _global_
# DreamerV3 on dm_control cartpole/balance (beyond the paper): DreamerV3's own configuration,
# as for the paper's tasks (docs/dreamerv3.md). Composes and builds; never trained here.
paper_settings: {env: cartpole_balance, algo: dreamerv3}   # checked against env.name, algo.name
episodes: 50
