# The original reward-machine code's DDPG recipes on the eight benchmark tasks:
# DDPG with CRM, HRM and the cross-product baseline, each with and without
# automated reward shaping x 4 seeds x 3M steps = 192 runs. This is the grid of
# the published reference curves (examples/reference/ddpg_crm_halfcheetah.csv,
# Half-Cheetah tasks 1 and 5), widened to all eight tasks; the study's own
# grid, with its defaults, is thesis.yaml.
#   rmc sweep examples/studies/original-ddpg.yaml --workers 8
#   rmc report runs/original-ddpg --reference examples/reference/ddpg_crm_halfcheetah.csv -o report/
# DDPG is trained as the original code trained it (the shipped presets
# original-ddpg-crm and original-ddpg-hrm: rmc train --list-presets); the
# cross-product baseline uses the same DDPG settings on the machine-augmented
# observation. Checkpoints and evaluations come every 50000 steps (the defaults),
# so a stopped or killed run loses at most that much.
name: original-ddpg
description: "Reward machines on Half-Cheetah and Ant: DDPG with CRM, HRM and the cross-product baseline, with and without shaping"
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
  - {name: ddpg-crm, preset: original-ddpg-crm}
  - {name: ddpg-crm-shaping, preset: original-ddpg-crm}
  - {name: ddpg-hrm, preset: original-ddpg-hrm}
  - {name: ddpg-hrm-shaping, preset: original-ddpg-hrm}
  - {name: ddpg-cross, set: &baselines_ddpg {learning_starts: 0, train_freq: 100, gradient_steps: 50, tau: 0.01,
                                             actor_lr: 0.0001, critic_lr: 0.001, critic_l2: 0.01, action_noise: 0.0,
                                             param_noise: 0.2, param_noise_interval: 50}}
  - {name: ddpg-cross-shaping, set: *baselines_ddpg}
seeds: 4
steps: 3e6
set:
  gamma: 0.99
  net_arch: [256, 256]
out: ../../runs/original-ddpg   # relative to this file's folder: the repository's runs/original-ddpg
