# SAC (TorchRL's SACLoss: clipped double-Q, no value net, tuned or fixed alpha); its settings
# (gamma, tau, learning rates, alpha) are algo.sac's.
name: sac
stacked: true   # true: the K-seed stacked SACLearner (fast, equal to SACLoss; the default);
                # false: torchrl.objectives.SACLoss through LossLearner, one seed at a time
