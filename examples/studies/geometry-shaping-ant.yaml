# Geometry shaping against none on the three Ant tasks, the project's fastest
# learner (SBX CrossQ-CRM, learning rate 1e-3), two seeds each, 1M steps:
# the time-to-solve benchmark's measure of what geometry shaping buys.
#   python benchmarks/time_to_solve.py --study examples/studies/geometry-shaping-ant.yaml
# The sbx-crossq-crm runs are the same runs as eight-tasks.yaml's (same settings).
name: geometry-shaping-ant
description: "SBX CrossQ-CRM with and without geometry shaping on the Ant tasks"
tasks:
  - rmdsl/Ant-Task1-v0
  - rmdsl/Ant-Task2-v0
  - rmdsl/Ant-Task3-v0
methods:
  - name: sbx-crossq-crm
    set: {learning_rate: 1e-3}
  - name: sbx-crossq-crm-geoshaping
    set: {learning_rate: 1e-3}
seeds: 2
steps: 1000000
set:
  eval_every: 10000
  eval_episodes: 5
  checkpoint_every: 50000
out: ../../runs/eight-tasks     # beside eight-tasks.yaml's runs: the unshaped runs are shared
