# The default planner with a one-step sampler distilled from it (issue 27): one network call of
# batch B per window in place of 8 guided calls of batch 2B. Sampling presets only: train the
# teacher with `default`, then `humanx train distill --teacher CKPT --out RUN --config
# default-onestep`; the distilled checkpoint carries this sampler in its own config, so react,
# serve, eval and the interaction step use it when they load that checkpoint.
# `humanx bench planner --config default,default-onestep --batch 1` times both windows in one run.
base: default
diffusion:
  sampler: distilled
  student_steps: 1
