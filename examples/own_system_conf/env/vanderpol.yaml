# A user's own system, outside the package: the Van der Pol oscillator of
# examples/own_system.py. `task` and `make` are the module's functions, named by _target_
# (the script's folder is on sys.path, so `own_system` imports from anywhere).
name: vanderpol
max_steps: 100             # null: the task's own max_episode_steps
task:
  _target_: own_system.vanderpol_task
make:
  _target_: own_system.make_vanderpol_env
  _partial_: true
