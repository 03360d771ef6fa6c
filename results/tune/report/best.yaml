# The best settings of the search 'hc1-crossq-crm' (examples/tuning/hc1-crossq-crm.yaml), written by rmc tune --best.
# Trial 3: solved 30000 at 100000 steps on seeds 0 (steps to solved (every episode >= 3 cycles, or >= 80% of episodes succeed; unsolved: 2 x the budget)).
# Confirmed first on the fresh seeds 1, 2: solved 130000.
#   rmc train rmdsl/HalfCheetah-Task1-v0 --config THIS_FILE --steps 100000
algo: crossq
method: crm
backend: sbx
eval_every: 10000
eval_episodes: 5
checkpoint_every: 10000
learning_rate: 0.0006510214363775301
batch_size: 267
net_arch: [512, 512]
