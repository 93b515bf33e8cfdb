# torchrl_oscar training: `oscar-train env=swingup algo=sac seed=3 episodes=20`
# Groups: env (the task), algo (oscar | sindy_sac | sac | dreamerv3), logger (csv | wandb |
# tensorboard | none), comparison (paper | like_for_like).
# The paper's per-task x algorithm hyperparameters live in conf/paper/<env>_<algo>.yaml and are
# selected from the env and algo choices (optional: a system of your own needs no preset);
# comparison=like_for_like then gives every algorithm the task's OSCAR networks and SAC settings.
# Every value stays overridable from the command line.
defaults:
  - _self_
  - env: mountaincar
  - algo: oscar
  - logger: csv
  - optional paper: ${env}_${algo}
  - comparison: paper
  - optional comparison/task@_global_: ${comparison}_${env}   # a comparison's per-task part

seed: 0                    # an int; or a list, seed=[0,1,2,3,4]: K seeds in one process (run_dir/seed<k>/)
episodes: 100              # real episodes (the paper's budget is set per task in conf/paper)
device: cpu
threads: 1                 # torch.set_num_threads
precision: fp32            # fp32 | bf16: the networks compute in bfloat16 (fp32 master weights)
compile: false             # torch.compile the stacked networks (faster with bf16; seconds to compile)
run_dir: ${oscar_run_dir:${resume},runs/${env.name}_${algo.name}_${oscar_seed_tag:${seed}}_${now:%Y%m%d_%H%M%S}}
resume: null               # a run_dir to continue from its checkpoint; auto: continue run_dir if it has one
checkpoint_every: 10       # episodes between checkpoints (one is always written at the end)
progress: true             # tqdm bar over real episodes
stop_at_return: null       # stop once a real episode (training or evaluation) returns this
stop_when_held: null       # N: stop a seed that has solved the task once its last N training
                           # returns all reached held_return (run.json records it; oscar-plot
held_return: null          # carries it forward); null: the task's solving bar

hydra:
  # Hydra writes nothing into run_dir: the run does, once it holds run_dir's lock (a launch the
  # lock refuses leaves a live run's folder as it was; a named resume of a missing folder
  # creates nothing). The run writes Hydra's snapshot (.hydra/<time>/: config, hydra,
  # overrides) and the job log (train.log) into run_dir (training/run_record.py:
  # open_run_folders).
  run:
    dir: .                 # Hydra's job folder (it creates it): the working directory
  sweep:                   # a sweep's job folders (conf/experiment: each job's run_dir)
    dir: multirun/${now:%Y%m%d_%H%M%S}
    subdir: ${hydra.job.num}
  output_subdir: null      # the run writes run_dir/.hydra/<time>/ instead
  job_logging:
    root:
      handlers: [console]  # train.log is opened by the run, in run_dir
    handlers:
      file:
        delay: true        # Hydra's own file handler: never opened
