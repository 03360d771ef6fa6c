# Geometry shaping against none, side by side on the same seeds: the Ant's
# task 3 (A or B, then C, D and back; 7 machine states) and task 2 on the 2D
# point mass, SAC-CRM with the defaults (2x64 networks for speed).
#   python benchmarks/time_to_solve.py --study examples/studies/geometry-shaping-toy.yaml
name: geometry-shaping-toy
description: "SAC-CRM with and without geometry shaping on the 2D point mass (Ant tasks 2 and 3)"
tasks:
  - rmdsl/Point2D-Task3-v0
  - rmdsl/Point2D-Task2-v0
methods:
  - sac-crm
  - sac-crm-geoshaping
seeds: 2
steps: 10000
set:
  net_arch: [64, 64]
  max_episode_steps: 200
  learning_starts: 500
  buffer_size: 50000
  checkpoint_every: 2000
  eval_every: 1000
  eval_episodes: 5
out: ../../runs/geometry-shaping-toy
