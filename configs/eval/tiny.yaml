# A few iterations per row on a handful of clips: the test of `humanx eval table` on a CPU.
#   humanx eval table --config configs/eval/tiny.yaml --out /tmp/table_tiny
base: tiny
iterations: 6
phases: [1, 0, 0]      # supervised phase only (the rollout phases are tested in test_train_planner)
set:
  - data.synthetic_n=24
  - planner_train.warmup=2
  - planner_train.log_every=2
  - planner_train.val_every=6
  - planner_train.ckpt_every=6
eval:
  n_clips: 280        # its first 32 test clips
  frames: 80
  seeds: 2
  iv_every: 80         # one frame per clip
  max_clips: 32        # R-precision needs batches of 32; Diversity (200 pairs) is left out
  latency_repeats: 3
videos: 1
ours: ours
out_dir: runs/table_tiny
rows:
  - {name: CAMDM-style, group: Baselines, model: camdm}
  - {name: InterFormer-style, group: Baselines, model: interformer}
  - {name: ours, group: Ours}
  - {name: ours + physics, group: Ours, physics: true, tracker: runs/no-tracker-here}
  - {name: unconstrained, group: Text, text: false}
