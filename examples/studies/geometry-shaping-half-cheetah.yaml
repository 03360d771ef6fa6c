# Geometry shaping against none on the Half-Cheetah tasks that are slowest
# to learn (task 3: A, B, C, back to B, C, D; 7 machine states), with the
# project's fastest learner (SBX CrossQ-CRM, learning rate 1e-3), the same
# seeds and evaluation as eight-tasks.yaml: the time-to-solve benchmark's
# measure of what geometry shaping buys on a real robot.
#   rmc sweep examples/studies/geometry-shaping-half-cheetah.yaml --only '*/sbx-crossq-crm-geoshaping/seed0'
#   python benchmarks/time_to_solve.py --study examples/studies/geometry-shaping-half-cheetah.yaml
# The unshaped runs are the same runs as eight-tasks.yaml's (same settings).
# The committed evidence (small files only) is under results/geometry-shaping-half-cheetah.
name: geometry-shaping-half-cheetah
description: "SBX CrossQ-CRM with and without geometry shaping on Half-Cheetah tasks 3 and 2"
tasks:
  - rmdsl/HalfCheetah-Task3-v0
  - rmdsl/HalfCheetah-Task2-v0
methods:
  - name: sbx-crossq-crm
    set: {learning_rate: 1e-3}
  - name: sbx-crossq-crm-geoshaping
    set: {learning_rate: 1e-3}
seeds: 2
steps: 400000
set:
  eval_every: 10000
  eval_episodes: 5
  checkpoint_every: 50000
out: ../../runs/eight-tasks     # beside eight-tasks.yaml's runs: the unshaped runs are shared
