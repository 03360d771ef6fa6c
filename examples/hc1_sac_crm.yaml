# SAC with counterfactual experiences (CRM) on Half-Cheetah task 1, the study's setup.
#   rmc train --config examples/hc1_sac_crm.yaml --out runs/hc1-sac-crm-0
# Keys not given here keep their defaults; `rmc train --set key=value` overrides any of them.
task: tasks/half_cheetah/task1.rm
algo: sac
method: crm
total_steps: 3000000
seed: 0
gamma: 0.99
net_arch: [256, 256]
# batch_size: null means 100 x (non-terminal machine states) = 200 here
batch_size: null
checkpoint_every: 50000
eval_every: 50000
eval_episodes: 5
