# The demo grid: two benchmark tasks on the toy point-mass domain, two methods,
# two seeds (8 runs of 3000 steps): a few minutes on 2 cores.
#   rmc sweep examples/studies/toy.yaml              # make (or finish) every run
#   rmc sweep examples/studies/toy.yaml --status     # from another shell, while it runs
#   rmc report runs/toy -o report/toy                # the figures and the summary
# Ctrl-C checkpoints every running run; the same command resumes. Checkpoints
# come every 500 steps, so a kill loses at most that much.
name: toy
description: "Half-Cheetah tasks 1 and 4 on a point mass moving along a line; SAC-CRM vs the cross-product SAC baseline"
tasks:
  - rmdsl/Point1D-Task1-v0
  - rmdsl/Point1D-Task4-v0
methods:
  - sac-crm
  - sac-cross
seeds: 2
steps: 3000
set:
  net_arch: [64, 64]
  max_episode_steps: 200        # 15 episodes per run, so the report's curves have points to show
  learning_starts: 500
  buffer_size: 20000
  checkpoint_every: 500
  eval_every: 1000
  eval_episodes: 2
out: ../../runs/toy            # relative to this file's folder: the repository's runs/toy
