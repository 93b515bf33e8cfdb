# @package _global_
# Learning under transition noise (docs/noise.md): MountainCar, OSCAR vs SINDy-SAC, the paper's per-task
# settings otherwise, three seeds per process (one job = one family x algorithm, seeds [0,1,2]).
# Run: oscar-train +experiment=noise_mountaincar                    (3 families x 2 algorithms)
#      oscar-train +experiment=noise_mountaincar env.noise.family=none env.noise.scale=0   (baseline)
#      oscar-train +experiment=noise_mountaincar env.noise.family=laplace 'seed=[3,4]' episodes=20
# Every job writes to multirun/noise_mountaincar/<family><scale>_<algo>_seeds0-2/seed<k>; rerunning
# the same command continues each job from its last checkpoint (resume=auto).
defaults:
  - override /env: mountaincar
  - override /hydra/launcher: joblib   # n_jobs=-1: one job per core

episodes: 10
run_dir: ${hydra:sweep.dir}/${hydra:sweep.subdir}
resume: auto
checkpoint_every: 1
progress: false

hydra:
  mode: MULTIRUN
  sweep:
    dir: multirun/noise_mountaincar
    subdir: ${env.noise.family}${env.noise.scale}_${algo.name}_${oscar_seed_tag:${seed}}
  sweeper:
    params:
      env.noise.family: gaussian,student_t,mixture
      env.noise.scale: 0.5       # the noise alone does not reach the goal (docs/noise.md)
      algo: oscar,sindy_sac
      seed: "[0,1,2]"            # one value: three seeds in one process
