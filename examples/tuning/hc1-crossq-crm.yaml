# A small real search: SBX CrossQ-CRM on Half-Cheetah task 1 (go to B, then
# back and forth between A and B), the project's fastest learner, over its
# learning rate, batch size and network width. Each trial trains 100k steps
# on one seed with a deterministic evaluation every 10k; the median pruner
# stops trials that are behind the earlier ones at the same step (from 30k
# steps on, after 3 finished trials). eight-tasks.yaml's recipe (learning rate
# 1e-3, batch 200, 2x256) solved the task at 60-70k steps in that study, so it
# is the first trial: the search has to beat it (in this search, on seed 0,
# it did not solve the task by 100k; results/tune has the whole search).
#   rmc tune examples/tuning/hc1-crossq-crm.yaml                 # make (or continue) the search
#   rmc tune examples/tuning/hc1-crossq-crm.yaml --status        # from another shell
#   rmc tune examples/tuning/hc1-crossq-crm.yaml --best -o best.yaml
#   rmc tune examples/tuning/hc1-crossq-crm.yaml --confirm 2     # the top 3 again on 2 fresh seeds
#   rmc tune examples/tuning/hc1-crossq-crm.yaml --report report/hc1-tuning
#   rmc train tasks/half_cheetah/task1.rm --config best.yaml --steps 400000
# benchmarks/tune_hc1.py runs it in the background and compares the result with the defaults.
name: hc1-crossq-crm
description: "SBX CrossQ-CRM on Half-Cheetah task 1: learning rate, batch size, network width"
tasks:
  - rmdsl/HalfCheetah-Task1-v0
method: sbx-crossq-crm
set:
  eval_every: 10000
  eval_episodes: 5
  checkpoint_every: 10000       # a pruned or interrupted trial keeps at most 10k steps of work undone
space:
  learning_rate: {log_uniform: [1e-4, 3e-3]}
  batch_size: {int: [100, 400], log: true}
  net_arch: {categorical: [[256, 256], [512, 512]]}
objective: solved              # steps to the first evaluation where every episode makes >= 3 round trips
steps: 100000
trials: 12
seeds: 1
pruner: {name: median, startup_trials: 3, warmup_steps: 30000}
sampler: {name: tpe, startup_trials: 4, seed: 0}
enqueue:
  - {learning_rate: 1e-3, batch_size: 200, net_arch: [256, 256]}   # eight-tasks.yaml's recipe (batch 100 x 2 states)
out: ../../runs/tune/hc1-crossq-crm
