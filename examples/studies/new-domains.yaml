# A task of a new domain trained to solved (issue 19): MiniGrid's office
# (tasks/minigrid/office.rm: coffee and mail, each delivered to the office,
# never stepping on a plant; 100-step episodes), DQN-CRM and HRM with DQN
# options, small networks, a deterministic evaluation of 5 episodes every
# 5k steps.
#   rmc sweep examples/studies/new-domains.yaml --only '*/dqn-crm/seed0'
#   python benchmarks/time_to_solve.py --study examples/studies/new-domains.yaml --table
# The committed evidence (small files only) is under results/new-domains.
name: new-domains
description: "A MiniGrid task trained to solved: DQN-CRM and DQN-HRM on the office"
tasks:
  - rmdsl/MiniGrid-Office-Task1-v0
methods:
  - dqn-crm
  - dqn-hrm
seeds: 2
steps: 100000
set:
  net_arch: [64, 64]
  learning_starts: 1000
  exploration_fraction: 0.3
  gamma: 0.9
  buffer_size: 100000
  train_freq: 4
  learning_rate: 1e-3
  target_update_interval: 500
  eval_every: 5000
  eval_episodes: 5
  checkpoint_every: 10000
out: ../../runs/new-domains
