# A running Ray cluster through Hydra's Ray launcher (pip install 'torchrl_oscar[cluster]'),
# one CPU per run:
#   ray start --head                                  # on the head node, then on each worker:
#   ray start --address=<head>:6379
#   oscar-train +experiment=fig2a_mountaincar_curves hydra/launcher=ray_cluster
# The address comes from RAY_ADDRESS (default "auto": the cluster this machine belongs to);
# With RAY_ADDRESS unset, hydra.launcher.ray.init.address=null starts a local Ray instance.
defaults:
  - ray
  - _self_

ray:
  init:
    address: ${oc.env:RAY_ADDRESS,auto}
  remote:
    num_cpus: ${threads}
