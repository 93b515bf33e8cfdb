# @package _global_
# Figure 2b: OSCAR on MountainCar for ball scales lambda in {0.01, 0.1, 1.0}.
# Run: oscar-train +experiment=fig2b_mountaincar_lambda            (the paper's 10 seeds)
#      oscar-train +experiment=fig2b_mountaincar_lambda 'seed=range(5)' episodes=20
# Jobs run in parallel with Hydra's joblib launcher (one job per core); on a cluster add
# hydra/launcher=slurm or hydra/launcher=ray_cluster (conf/hydra/launcher). Every job writes to
# multirun/fig2b_mountaincar_lambda/<job>; rerunning the same command continues each job from its last checkpoint
# (resume=auto), so a larger episodes= extends a finished sweep.
defaults:
  - override /env: mountaincar
  - override /algo: oscar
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
    dir: multirun/fig2b_mountaincar_lambda
    subdir: lambda${algo.ball.scale}_${oscar_seed_tag:${seed}}
  sweeper:
    params:
      algo.ball.scale: 0.01,0.1,1.0
      seed: range(10)
