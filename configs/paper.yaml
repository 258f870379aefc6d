# The paper's sizes: DiT denoiser with 8 layers and 512 hidden (MLP ratio 4, as DiT), T=8, w=5,
# h=20, k=40, loss weights 0.2 / 0.5 / 0.1.
base: default
denoiser:
  layers: 8
  hidden: 512
  heads: 8
  mlp_ratio: 4.0
