# @package _global_
# Learning under transition noise (docs/noise.md): Acrobot, OSCAR vs SAC, the paper's per-task
# settings otherwise, three seeds per process (one job = one family x algorithm, seeds [0,1,2]).
# Run: oscar-train +experiment=noise_acrobot                    (3 families x 2 algorithms)
#      oscar-train +experiment=noise_acrobot env.noise.family=none env.noise.scale=0   (baseline)
#      oscar-train +experiment=noise_acrobot env.noise.family=laplace 'seed=[3,4]' episodes=80
# Every job writes to multirun/noise_acrobot/<family><scale>_<algo>_seeds0-2/seed<k>; rerunning
# the same command continues each job from its last checkpoint (resume=auto).
defaults:
  - override /env: acrobot
  - override /hydra/launcher: joblib   # n_jobs=-1: one job per core

episodes: 40
run_dir: ${hydra:sweep.dir}/${hydra:sweep.subdir}
resume: auto
checkpoint_every: 1
progress: false

hydra:
  mode: MULTIRUN
  sweep:
    dir: multirun/noise_acrobot
    subdir: ${env.noise.family}${env.noise.scale}_${algo.name}_${oscar_seed_tag:${seed}}
  sweeper:
    params:
      env.noise.family: gaussian,student_t,mixture
      env.noise.scale: 0.1       # at 0.2 and above the noise alone reaches the goal (docs/noise.md)
      algo: oscar,sac
      seed: "[0,1,2]"            # one value: three seeds in one process
