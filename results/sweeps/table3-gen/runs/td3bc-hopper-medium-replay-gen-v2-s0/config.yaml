algo: td3bc
task: hopper-medium-replay-gen-v2
dataset: data/hopper-medium-replay-gen-v2.hdf5
seed: 0
device: cpu
train:
  steps: 100000
  batch_size: 256
  eval_every: 5000
  eval_episodes: 10
  eval_envs: 10
  log_every: 1000
  checkpoint_every: 5000
  time_limits: drop
  normalize_states: true
  state_norm_eps: 0.001
  threads: 0
  precision: bf16
actor:
  hidden:
  - 256
  - 256
  lr: 0.0003
  alpha: 2.5
  policy_delay: 2
  policy_noise: 0.2
  noise_clip: 0.5
critic:
  n_critics: 2
  n_quantiles: 1
  hidden:
  - 256
  - 256
  lr: 0.0003
  gamma: 0.99
  tau: 0.005
  kappa: 1.0
truncation:
  eta: 100.0
  c_min: 10
  c_max: 60
uncertainty:
  feature_dim: 8
  layers: 2
  spectral_bound: 0.9
  power_iters: 50
  k: 5
  calibration: two-point
  reference_quantile: 0.5
  reference_samples: 10000
  ood_noise: 1.0
  query: policy
