# A search over the learning rate alone on the toy point mass: Half-Cheetah
# task 1 (go to B, then back and forth between A and B) on a point mass
# moving along a line, SAC-CRM with small networks. Minutes on 2 cores.
#   rmc tune examples/tuning/toy-learning-rate.yaml --workers 2
#   rmc tune examples/tuning/toy-learning-rate.yaml --status
#   rmc tune examples/tuning/toy-learning-rate.yaml --report report/toy-tuning
#   rmc tune examples/tuning/toy-learning-rate.yaml --best -o best.yaml
#   rmc train rmdsl/Point1D-Task1-v0 --config best.yaml --steps 3000
name: toy-learning-rate
description: "SAC-CRM on the 1D point mass (Half-Cheetah task 1): the learning rate"
tasks:
  - rmdsl/Point1D-Task1-v0
method: sac-crm
set:
  net_arch: [32, 32]
  tau: 0.02
  learning_starts: 300
  buffer_size: 20000
  batch_size: 64                # below CRM's default (100 per machine state): cheaper updates on a tiny task
  max_episode_steps: 150        # also the evaluation episodes: 3 round trips fit in 150 steps
  eval_every: 500
  eval_episodes: 2
  checkpoint_every: 500
space:
  learning_rate: {log_uniform: [1e-5, 3e-2]}
objective: solved              # steps to the first evaluation where every episode makes >= 3 round trips
steps: 3000
trials: 6
seeds: 1
pruner: {name: median, startup_trials: 2, warmup_steps: 1000}
sampler: {name: tpe, startup_trials: 3, seed: 0}
out: ../../runs/tune/toy-learning-rate
