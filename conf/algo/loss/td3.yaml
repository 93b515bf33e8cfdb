# TD3 (TorchRL's TD3Loss: twin critics, target policy smoothing, delayed actor updates) with
# Gaussian exploration noise on a deterministic actor. gamma, tau, actor_lr, critic_lr and
# loss_function come from algo.sac (the per-task settings); the alpha keys there are unused.
# With seed=[...] the K seeds are trained one after another in the process (no stacking).
name: td3
stacked: false
policy_noise: 0.2          # std of the target-policy smoothing noise (TD3Loss)
noise_clip: 0.5            # its clip
policy_delay: 2            # the actor and the targets step every 2nd update
exploration_noise: 0.1     # std of the Gaussian noise on the action when acting (collection, imagination)
actor:                     # TD3's actor: deterministic, tanh into the action bounds
  _target_: torchrl_oscar.agents.make_deterministic_actor
  _partial_: true
  num_cells: ${...network.actor.num_cells}
  layer_norm: ${...network.actor.layer_norm}
