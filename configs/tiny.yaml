# Tiny sizes for tests and smoke runs on the CPU.
base: default
data:
  synthetic_n: 24
denoiser:
  layers: 1
  hidden: 32
  heads: 2
planner_train:
  batch: 4
  warmup: 2
  phase_steps: [4, 3, 3]
  log_every: 2
  val_every: 5
  ckpt_every: 5
tracker:
  policy_hidden: [16]
  value_hidden: [16]
  env: {episode_length: 20, reset_kinematics: false}
  synthetic_clips: 24
  cmu_dir: ""
  num_envs: 8
  unroll_length: 10
  batch_size: 8
  num_minibatches: 2
  num_updates_per_batch: 1
  learning_rate: 0.001
  total_steps: 960
  epoch_steps: 320
  eval_envs: 4
