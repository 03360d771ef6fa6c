# The study's grid (TASKS.md, "Training setup of the study"): the eight
# benchmark tasks x SAC, TD3, DDPG and PPO with CRM, HRM with DDPG option
# policies and a DQN controller, and the cross-product baseline of each
# algorithm x 4 seeds x 3M steps = 288 runs, all with the study's defaults
# (2x256 ReLU networks, batch 100 per machine state for CRM and per option
# for HRM, discount 0.99: what `rmc train` does without flags).
#   rmc sweep examples/studies/thesis.yaml --workers 8                      # on one machine
#   rmc sweep examples/studies/thesis.yaml --backend ray --address auto    # on a Ray cluster
#   rmc sweep examples/studies/thesis.yaml --status                        # from another shell
#   rmc report runs/thesis --reference examples/reference/ddpg_crm_halfcheetah.csv -o report/
# The automated reward shaping arm is the same grid with "-shaping" labels
# (sac-crm-shaping, ...): add them to `methods` to run it too (576 runs).
# Checkpoints and evaluations come every 50000 steps (the defaults), so a
# stopped or killed run loses at most that much.
name: thesis
description: "Reward machines on Half-Cheetah and Ant: CRM with SAC, TD3, DDPG and PPO, HRM, and the cross-product baselines"
tasks:
  - rmdsl/HalfCheetah-Task1-v0
  - rmdsl/HalfCheetah-Task2-v0
  - rmdsl/HalfCheetah-Task3-v0
  - rmdsl/HalfCheetah-Task4-v0
  - rmdsl/HalfCheetah-Task5-v0
  - rmdsl/Ant-Task1-v0
  - rmdsl/Ant-Task2-v0
  - rmdsl/Ant-Task3-v0
methods:
  - sac-crm
  - td3-crm
  - ddpg-crm
  - ppo-crm
  - ddpg-hrm
  - sac-cross
  - td3-cross
  - ddpg-cross
  - ppo-cross
seeds: 4
steps: 3e6
out: ../../runs/thesis          # relative to this file's folder: the repository's runs/thesis
