# The paper-size planner (8 layers x 512) with a one-step sampler distilled from it (issue 27);
# see configs/default-onestep.yaml for how the preset is used.
base: paper
diffusion:
  sampler: distilled
  student_steps: 1
