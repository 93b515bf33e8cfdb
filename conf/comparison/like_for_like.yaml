# @package _global_
# Like-for-like: every SAC-based algorithm (oscar, sindy_sac, sac; any algo/loss) gets the task's
# OSCAR networks and SAC settings: actor and critics 2 x 256 with LayerNorm, log-std in [-5, 2],
# and OSCAR's gamma, tau, learning rates and alpha settings on this task (the per-task part is in
# comparison/task/like_for_like_<env>.yaml, which config.yaml selects; on the other tasks the
# presets already agree).
# What stays method-specific: the model (algo.model, algo.ball, algo.sampler, algo.sindy,
# algo.model_env), whether W is in the networks' input (algo.model_in_state), the buffers and
# batches (algo.imagined_batch, algo.batch_size, algo.imagined_buffer_size,
# algo.updates_per_real_step) and the Dyna budget (algo.imagined_steps*).
# DreamerV3 has networks of its own: it is refused here.
comparison: like_for_like
algo:
  network:
    actor:
      num_cells: [256, 256]
      layer_norm: true
      log_std_bounds: [-5.0, 2.0]
    critic:
      num_cells: [256, 256]
      layer_norm: true
