# Small, fast planner for the built-in data and live CPU use. 4 layers x 256 hidden, MLP ratio 2:
# 4.3M parameters, 48.9 ms per guided 8-step window at batch 1 on the 2-core CPU
# (`humanx bench planner --config default --batch 1`); see benchmarks/NOTES.md for the sizes compared.
denoiser:
  layers: 4
  hidden: 256
  heads: 4
  mlp_ratio: 2.0
# Tracker: Brax PPO settings sized for one GPU (H100/H200); see benchmarks/NOTES.md "Tracker".
tracker:
  num_envs: 4096
  unroll_length: 20
  batch_size: 1024
  num_minibatches: 16
  num_updates_per_batch: 4
  learning_rate: 0.0003
  entropy_cost: 0.001
  discounting: 0.97
  total_steps: 200000000
  epoch_steps: 2000000
  eval_envs: 256
