# OSCAR (Algorithm 2): E-SINDy + confidence ball + Thompson-sampled models; SAC on s ‖ vec(W)
# trained Dyna-style on imagined batches that are consumed directly (not stored).
defaults:
  - loss: sac              # the loss: sac | td3 | ddpg | iql | redq | crossq (algo/loss=ddpg; conf/algo/loss)
  - _self_

name: oscar
model: ensemble            # ensemble | center | none | latent: models sampled from the ball (Thompson sampling)
model_in_state: true       # actor and critics read the extended state s ‖ vec(W)
warmup_episodes: 1         # random-policy episodes before the first fit
freeze_model_after: null   # episode after which SINDy and the ball stop learning (null: never; diagnosis)
imagined_batch: 512        # b: imagined environments per step (= SAC batch)
imagined_steps: 5000       # N_m imagined steps (one SAC update each) per real episode
imagined_steps_per_real_step: null  # alternative to imagined_steps: N_m = this x episode length
imagined_buffer_size: 0    # 0: the imagined batch is consumed directly (the paper); >0: replayed
real_fraction: 0.0         # real transitions (with W = the ball centre) added to each update, x b
eval_every: 5              # episodes between evaluations of the deterministic policy
eval_episodes: 1
updates_per_real_step: 0   # must be 0: the real buffer holds no W for s ‖ vec(W)
real_buffer_size: 1000000
ball:
  scale: 0.1               # lambda: beta ~ U[0, lambda]
  ridge: 1.0e-3            # alpha in Lambda + alpha I
library: null              # a FeatureLibrary _target_; null: the task's (paper) library
sindy:                     # the SINDy fitter; swap with any callable(library, n_states, seed)
  _target_: torchrl_oscar.SINDyDynamics
  _partial_: true
  n_models: 20
  threshold: 1.0e-3
  ridge: 1.0e-3
  aggregation: median
  fitter: gram             # pysindy | gram: same models, gram refits in ms (docs/sindy_fitters.md)
  bagging: poisson         # gram: online Poisson(1) bags kept between fits | bootstrap (pysindy's)
sampler:                   # the model sampler; called with (ball, scale, seed)
  _target_: torchrl_oscar.ModelSampler
  _partial_: true
  mode: thompson
  null_space: keep         # keep | drop: no noise along directions no datum excites (docs/acrobot.md)
model_env:
  resample: step           # fresh models every imagined step (the paper) or once per episode
  acting_model: true       # act on a different sampled model m' (Algorithm 2, lines 21-25)
  on_limits: terminate     # leaving Table-1 limits: terminate (authors' code) | truncate (App. D text)
  clamp_physics: false     # apply the simulator's own clipping (MountainCar wall) first
network:
  actor:
    _target_: torchrl_oscar.agents.make_actor
    _partial_: true
    num_cells: [256, 256]
    layer_norm: true
    log_std_bounds: [-5.0, 2.0]
  critic:
    _target_: torchrl_oscar.agents.make_critic
    _partial_: true
    num_cells: [256, 256]
    layer_norm: true
sac:
  gamma: 0.99
  tau: 0.005
  actor_lr: 3.0e-4
  critic_lr: 1.0e-3
  alpha_lr: 3.0e-4
  alpha_init: 1.0
  fixed_alpha: false
  loss_function: l2
