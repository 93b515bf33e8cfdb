# A private Ray instance on this machine, started for the sweep and gone with it, through Hydra's
# Ray launcher (pip install 'torchrl_oscar[cluster]'); one Ray task per run with the run's
# `threads` CPUs. No `ray start` and no token to make by hand (ray.init makes one if none exists):
#   oscar-train +experiment=fig2a_mountaincar_curves hydra/launcher=ray_local
# address=local always starts a new instance. Ray's default (null) would attach to the cluster
# named in Ray's session file (ray_current_cluster in Ray's temp folder), even one that has ended.
# Ray binds the instance to this machine's network address; RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0
# in the environment makes it use 127.0.0.1 (Ray's single-machine mode; docs/cluster.md).
defaults:
  - ray
  - _self_

ray:
  init:
    address: local
    num_cpus: null            # every core here; hydra.launcher.ray.init.num_cpus=N caps it
    include_dashboard: false
  remote:
    num_cpus: ${threads}
