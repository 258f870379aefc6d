# Small, fast planner for the built-in data and live CPU use. 4 layers x 256 hidden, MLP ratio 2:
# 4.3M parameters, 48.9 ms per guided 8-step window at batch 1 on the 2-core CPU
# (`humanx bench planner --config default --batch 1`); see benchmarks/NOTES.md for the sizes compared.
denoiser:
  layers: 4
  hidden: 256
  heads: 4
  mlp_ratio: 2.0
