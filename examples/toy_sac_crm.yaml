# A minutes-long run on the toy point-mass domain: Half-Cheetah task 1 (go to B,
# then back and forth between A and B) on a point mass moving along a line.
#   rmc train --config examples/toy_sac_crm.yaml --out runs/toy-sac-crm-0
task: rmdsl/Point1D-Task1-v0
algo: sac
method: crm
total_steps: 10000
net_arch: [64, 64]
learning_starts: 500
eval_every: 2000
eval_episodes: 3
checkpoint_every: 2000
