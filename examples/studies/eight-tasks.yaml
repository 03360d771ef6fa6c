# All eight benchmark tasks solved (issue: "All eight tasks solved"): the
# project's fastest learner, SBX CrossQ-CRM (CrossQ's own learning rate,
# 1e-3), the study's SAC-CRM (SB3, the defaults) and HRM-DDPG (the preset
# original-ddpg-hrm), two seeds each, with a
# deterministic evaluation of 5 episodes every 10k steps (eval.csv, which
# also records the wall-clock hours each run has trained).
# Budgets: 400k steps on Half-Cheetah, 1M on the Ant.
#   rmc sweep examples/studies/eight-tasks.yaml --workers 2            # make (or continue) every run
#   rmc sweep examples/studies/eight-tasks.yaml --only '*/sbx-crossq-crm/seed0'   # part of the grid first
#   rmc sweep examples/studies/eight-tasks.yaml --status               # from another shell
#   python benchmarks/time_to_solve.py --runs runs/eight-tasks         # steps and hours to solved, per task
#   rmc report runs/eight-tasks -o report/eight-tasks                  # curves and summary
# The committed evidence (small files only) is under results/eight-tasks:
#   rmc report results/eight-tasks -o report/eight-tasks
name: eight-tasks
description: "The eight benchmark tasks: SBX CrossQ-CRM, SAC-CRM and HRM-DDPG, time to solve"
tasks:
  - {task: rmdsl/HalfCheetah-Task1-v0, steps: 400000}
  - {task: rmdsl/HalfCheetah-Task2-v0, steps: 400000}
  - {task: rmdsl/HalfCheetah-Task3-v0, steps: 400000}
  - {task: rmdsl/HalfCheetah-Task4-v0, steps: 400000}
  - {task: rmdsl/HalfCheetah-Task5-v0, steps: 400000}
  - {task: rmdsl/Ant-Task1-v0, steps: 1000000}
  - {task: rmdsl/Ant-Task2-v0, steps: 1000000}
  - {task: rmdsl/Ant-Task3-v0, steps: 1000000}
methods:
  - name: sbx-crossq-crm
    set: {learning_rate: 1e-3}
  - sac-crm
  # HRM with DDPG options, as the original code trained it on Half-Cheetah
  # (strong on its forward task 5). Like every method it spans the whole grid;
  # so far it has been run on Half-Cheetah (tasks 1, 3-5; on 3 and 4 CRM from
  # scratch never reached the final point by 100k steps):
  #   rmc sweep examples/studies/eight-tasks.yaml --only 'half_cheetah_task[345]/ddpg-hrm/*'
  - name: ddpg-hrm
    preset: original-ddpg-hrm
seeds: 2
steps: 400000
set:
  eval_every: 10000
  eval_episodes: 5
  checkpoint_every: 50000
out: ../../runs/eight-tasks     # relative to this file's folder: the repository's runs/eight-tasks
