# @package _global_
# The settings of OSCAR on the Van der Pol oscillator (config.yaml loads paper/<env>_<algo>):
# your system's own "paper" settings. These are the example's tiny budget.
paper_settings: {env: vanderpol, algo: oscar}   # checked against env.name, algo.name
episodes: 4
algo:
  ball:
    scale: 0.1
  imagined_batch: 64
  imagined_steps: 200
  eval_every: 2
