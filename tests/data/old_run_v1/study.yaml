# The study whose sweep holds run/ (tests/test_old_run_dir.py copies run/ to
# OUT/<task label>/sac-crm/seed0): these settings are the ones run/ was made with.
name: old-run-v1
tasks:
  - rmdsl/Point1D-Task1-v0
methods:
  - sac-crm
seeds: 1
steps: 600
set:
  net_arch: [16, 16]
  buffer_size: 2000
  learning_starts: 100
  max_episode_steps: 100
  checkpoint_every: 300
  eval_every: 300
  eval_episodes: 1
out: sweep
