versions:
  python: 3.11.7
  rmdsl: 0.1.0
  numpy: 2.4.6
  torch: 2.13.0+cpu
  stable_baselines3: 2.9.2
  gymnasium: 1.4.0
  mujoco: 4.1.0
  lark: 1.3.1
  sb3_contrib: 2.9.2
  sbx_rl: 0.28.0
  jax: 0.10.2
  jaxlib: 0.10.2
  flax: 0.12.8
  optax: 0.2.9
seed: 2
command:
- /work/main/rmdsl/__main__.py
- sweep
- /work/main/runs/tune/hc1-crossq-crm-defaults.yaml
- --workers
- '2'
- --no-progress
