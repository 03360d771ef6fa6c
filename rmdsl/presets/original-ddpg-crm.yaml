# DDPG-CRM as the original reward-machine code trained it on Half-Cheetah.
#
# Read from the original code (Toro Icarte et al., JAIR 2022; repository
# reward_machines): scripts/run_cheetah.sh passes only
# `--alg=ddpg --use_crm --gamma=0.99`; the settings then come from
# src/rl_agents/ddpg/defaults.py (half_cheetah_environment: mlp 2x256 ReLU,
# batch_size 100, normalize_observations False) on top of the defaults of
# rl_agents/ddpg/ddpg.py's learn() (adaptive-param_0.2 noise, critic L2 1e-2,
# actor/critic lr 1e-4/1e-3, tau 0.01, 50 updates per 100 steps,
# param_noise_adaption_interval 50) and OpenAI baselines' DDPG learner. The
# published run log (results/crm/cheetah/M1/0/log.txt) confirms them:
# actor and critic shapes [in, 256, 256, out], batch_size 200 for the
# 2-state machine, normalize_observations False, no action noise,
# AdaptiveParamNoiseSpec(0.2, 0.2, adoption_coefficient=1.01).
name: original-ddpg-crm
reproduces: "DDPG-CRM of the original reward-machine code on Half-Cheetah (reference/ddpg_crm_halfcheetah.csv, method ddpg-crm)"
departures:
  - "Network initialisation is PyTorch's, not baselines' orthogonal hidden layers and +-3e-3 uniform output layers."
  - "The counterfactual experiences are drawn uniformly from the real steps expanded per machine state at sample time (rmdsl's CRM buffer); the original appended every experience to one FIFO memory of n x 1e6. Same distribution while the buffer is not full."
  - "HalfCheetah-v5 instead of v3 (gymnasium's current MuJoCo bindings)."
settings:
  algo: ddpg
  method: crm
  gamma: 0.99
  net_arch: [256, 256]
  activation: relu
  # batch_size: derived, 100 per non-terminal machine state (the original multiplies its 100 by the states)
  buffer_size: 1000000
  learning_starts: 0          # baselines has no warm-up: the perturbed actor acts from the first step
  train_freq: 100             # nb_rollout_steps
  gradient_steps: 50          # nb_train_steps
  tau: 0.01
  actor_lr: 0.0001
  critic_lr: 0.001
  critic_l2: 0.01
  action_noise: 0.0
  normalize_obs: false        # the original's Half-Cheetah defaults: normalize_observations=False (its log: obs_rms None)
  param_noise: 0.2            # adaptive-param_0.2: initial and desired action stddev
  param_noise_interval: 50
  crm_prune: true             # the original adds only experiences of states reachable given the previous step
