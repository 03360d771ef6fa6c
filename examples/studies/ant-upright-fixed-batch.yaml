# The upright Ant tasks (examples/tasks/ant_task*_upright.rm) with CRM's
# fixed batch (crm_batch: fixed, 100 samples per update instead of 100 per
# machine state): SBX CrossQ-CRM with geometry shaping, as in ant-upright.yaml.
# Why: Ant task 3's machine has 7 states, so the default batch is 700 and a
# step costs about 4x one of Ant task 1 (11 against 30 steps/s on one core);
# the fixed batch makes a step about as cheap as on a 1-state task
# (benchmarks/README.md, the batch study). Does the Ant still learn with it?
#   rmc sweep examples/studies/ant-upright-fixed-batch.yaml --only 'tasks_ant_task3_upright/*/seed0'
#   python benchmarks/time_to_solve.py --study examples/studies/ant-upright-fixed-batch.yaml
name: ant-upright-fixed-batch
description: "Ant tasks 1-3, falling ends the episode at a price: SBX CrossQ-CRM with geometry shaping and CRM's fixed batch"
tasks:
  - ../tasks/ant_task1_upright.rm
  - ../tasks/ant_task2_upright.rm
  - ../tasks/ant_task3_upright.rm
methods:
  - name: sbx-crossq-crm-geoshaping
    set: {learning_rate: 1e-3, crm_batch: fixed}
seeds: 2
steps: 1000000
set:
  eval_every: 10000
  eval_episodes: 5
  checkpoint_every: 50000
out: ../../runs/ant-upright-fixed-batch
