# @package _global_
# Figure 2a: MountainCar learning curves, OSCAR vs SINDy-SAC vs SAC vs DreamerV3 (the paper's per-task settings).
# Run: oscar-train +experiment=fig2a_mountaincar_curves            (the paper's 10 seeds)
#      oscar-train +experiment=fig2a_mountaincar_curves 'seed=range(5)' episodes=20
# Jobs run in parallel with Hydra's joblib launcher (one job per core); on a cluster add
# hydra/launcher=slurm or hydra/launcher=ray_cluster (conf/hydra/launcher). Every job writes to
# multirun/fig2a_mountaincar_curves/<job>; rerunning the same command continues each job from its last checkpoint
# (resume=auto), so a larger episodes= extends a finished sweep.
defaults:
  - override /env: mountaincar
  - override /hydra/launcher: joblib   # n_jobs=-1: one job per core

run_dir: ${hydra:sweep.dir}/${hydra:sweep.subdir}
resume: auto
checkpoint_every: 1
progress: false
stop_when_held: 10   # a seed that solved (>= 90 once) and then reached the flag in 10 episodes in a
held_return: 50      # row stops (a flag episode returns 100 - action cost, a miss <= 0); oscar-plot
                     # carries it forward, dashed

hydra:
  mode: MULTIRUN
  sweep:
    dir: multirun/fig2a_mountaincar_curves
    subdir: ${algo.name}_${oscar_seed_tag:${seed}}
  sweeper:
    params:
      algo: oscar,sindy_sac,sac,dreamerv3   # DreamerV3 at train ratio 256: 12–20 h per seed on one CPU core (docs/dreamerv3.md)
      seed: range(10)
