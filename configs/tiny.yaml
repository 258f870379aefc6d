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
