# The Ant tasks with the ant kept on its feet (examples/tasks/ant_task*_upright.rm:
# the episode ends, at a price of 1000, when the torso lies on the ground),
# SBX CrossQ-CRM (learning rate 1e-3) with geometry shaping and without:
# does removing the flipped-ant trap let the Ant learn? (issue 16)
#   rmc sweep examples/studies/ant-upright.yaml --only '*/sbx-crossq-crm-geoshaping/seed0'
#   python benchmarks/time_to_solve.py --study examples/studies/ant-upright.yaml
# The committed evidence (small files only) is under results/ant-upright.
name: ant-upright
description: "Ant tasks 1-3, falling ends the episode at a price: SBX CrossQ-CRM with and without geometry shaping"
tasks:
  - ../tasks/ant_task1_upright.rm
  - ../tasks/ant_task2_upright.rm
  - ../tasks/ant_task3_upright.rm
methods:
  - name: sbx-crossq-crm-geoshaping
    set: {learning_rate: 1e-3}
  - name: sbx-crossq-crm
    set: {learning_rate: 1e-3}
seeds: 2
steps: 1000000
set:
  eval_every: 10000
  eval_episodes: 5
  checkpoint_every: 50000
out: ../../runs/ant-upright
