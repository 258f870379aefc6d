# The paper's sizes: DiT denoiser with 8 layers and 512 hidden, T=8, w=5, h=20, k=40.
base: default
denoiser:
  layers: 8
  hidden: 512
  heads: 8
