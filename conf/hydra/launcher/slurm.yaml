# Slurm through Hydra's submitit launcher (pip install 'torchrl_oscar[cluster]'): the sweep
# becomes one job array, one CPU task per run (with the run's `threads` cores).
#   oscar-train +experiment=fig2a_mountaincar_curves hydra/launcher=slurm \
#     hydra.launcher.partition=cpu hydra.launcher.timeout_min=600
# A job that hits its time limit is requeued (max_num_timeout) and, with the experiments'
# resume=auto, continues from its last checkpoint; so does one requeued or pre-empted (SIGTERM:
# the episode finishes and is checkpointed). docs/cluster.md says what happens when, and
# scripts/local_slurm.sh starts a single-node Slurm on this machine to try it.
defaults:
  - submitit_slurm
  - _self_

cpus_per_task: ${threads}     # the run's torch threads
mem_gb: 4                     # a MountainCar OSCAR job used 0.6 GiB here (docs/results.md)
timeout_min: 720              # MountainCar OSCAR: ~150 s per episode on one core
max_num_timeout: 5
array_parallelism: 256
