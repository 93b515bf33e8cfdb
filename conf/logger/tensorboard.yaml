# TensorBoard event files under <run_dir>/<exp_name>/.
_target_: torchrl_oscar.training.loggers.ResumableTensorboardLogger
_partial_: true
