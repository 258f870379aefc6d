# Small, fast planner for the built-in data and live CPU use (see benchmarks/NOTES.md for why).
denoiser:
  layers: 4
  hidden: 256
  heads: 4
