# HRM with DDPG options as the original reward-machine code trained it on Half-Cheetah.
#
# Read from the original code (repository reward_machines):
# scripts/run_cheetah.sh passes `--alg=dhrm --gamma=0.99 --r_max=1000`;
# rl_agents/dhrm/defaults.py (half_cheetah_environment) sets use_ddpg=True,
# gamma 0.99, the controller (DQN: mlp 2x64 ReLU, lr 1e-3, epsilon 0.1,
# batch 32, buffer 50000, learning_starts 100, target update every 100
# decisions) and the options (DDPG: mlp 2x256 ReLU, adaptive-param_0.2
# noise adapted every 50 updates, critic L2 1e-2, actor/critic lr 1e-4/1e-3,
# tau 0.01, 50 updates per 100 steps, batch 100 per option, buffer 1e6 per
# option, normalize_observations False); rl_agents/dhrm/options.py
# (OptionDDPG) multiplies batch and buffer by the number of options and
# redraws the parameter noise at every episode start.
name: original-ddpg-hrm
reproduces: "HRM with DDPG options of the original reward-machine code on Half-Cheetah (reference/ddpg_crm_halfcheetah.csv, method hrm-ddpg)"
departures:
  - "The controller is rmdsl's masked DQN (Huber loss, gradient norm 10); the original's build_graph may differ in the use of double Q-learning."
  - "Network initialisation is PyTorch's, not baselines'."
  - "HalfCheetah-v5 instead of v3."
settings:
  algo: ddpg
  method: hrm
  gamma: 0.99
  net_arch: [256, 256]
  activation: relu
  # batch_size: derived, 100 per option (the original multiplies its 100 by the options)
  buffer_size: 1000000
  learning_starts: 0
  train_freq: 100
  gradient_steps: 50
  tau: 0.01
  actor_lr: 0.0001
  critic_lr: 0.001
  critic_l2: 0.01
  action_noise: 0.0
  normalize_obs: false        # the original's Half-Cheetah defaults: normalize_observations=False (its log: obs_rms None)
  param_noise: 0.2
  param_noise_interval: 50
  hrm_r_max: 1000.0            # --r_max=1000
  hrm_r_min: 0.0
  hrm_controller_net_arch: [64, 64]
  hrm_controller_lr: 0.001
  hrm_controller_exploration: 0.1
  hrm_controller_batch_size: 32
  hrm_controller_buffer_size: 50000
  hrm_controller_learning_starts: 100
  hrm_controller_target_update_interval: 100
