# A running Ray cluster through Hydra's Ray launcher (pip install 'torchrl_oscar[cluster]'), one
# Ray task per run with the run's `threads` CPUs:
#   ray get-auth-token --generate      # once: ray 2.61's `ray start` refuses to start without
#                                      # a token; this writes ~/.ray/auth_token, which every node
#                                      # and the machine running oscar-train need (or
#                                      # RAY_AUTH_TOKEN_PATH naming a copy)
#   ray start --head --port=6379       # on the head node (--num-cpus=N caps what it offers)
#   ray start --address=<head>:6379    # on each worker node
#   RAY_ADDRESS=<head>:6379 oscar-train +experiment=fig2a_mountaincar_curves hydra/launcher=ray_cluster
#   ray stop                           # on each node, when done
# As run here (ray 2.61, hydra-ray-launcher 1.2.2; one machine, loopback only; "…" = the tiny
# budget of tests/test_cluster.py, which runs the same):
#   ray get-auth-token --generate
#   RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 ray start --head --node-ip-address=127.0.0.1 --port=46379 \
#     --num-cpus=2 --include-dashboard=false --disable-usage-stats --block
#   RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 RAY_ADDRESS=127.0.0.1:46379 oscar-train \
#     +experiment=fig2a_mountaincar_curves hydra/launcher=ray_cluster algo=sac 'seed=0,1' …
# (ray 2.61 replaces --node-ip-address=127.0.0.1 by the machine's network address unless
# RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, Ray's single-machine mode: docs/cluster.md.)
# The address comes from RAY_ADDRESS (default "auto": the cluster `ray start` last started on this
# machine). For a private Ray instance on one machine use hydra/launcher=ray_local instead.
defaults:
  - ray
  - _self_

ray:
  init:
    address: ${oc.env:RAY_ADDRESS,auto}
    # hydra-ray-launcher 1.2.2 sets object_store_memory (75 MiB) unless the key is present, and
    # ray.init refuses it when connecting to a running cluster ("When connecting to an existing
    # cluster, object_store_memory must not be provided"): the cluster sized its store itself.
    object_store_memory: null
  remote:
    num_cpus: ${threads}
