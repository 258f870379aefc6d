# The comparison and ablation rows of configs/eval/table.yaml at a small scale that fits about
# 40 minutes of wall time on ONE core of the 2-core development CPU (no GPU); the numbers in
# docs/results.md "Comparison and ablations (small CPU run, 2026-12-13)" come from:
#   nice -n 5 taskset -c 1 humanx eval table --config configs/eval/cpu_small.yaml \
#       --out runs/table_cpu --max-seconds 2820        # [--resume] to continue
#   humanx eval table --config configs/eval/cpu_small.yaml --out runs/table_cpu --resume \
#       --report runs/table_cpu/report
# Sized from a timed probe (runs/scratch/table_probe, batch 32, one core): ~0.4 s per supervised
# iteration and ~1.5 s per mixed/rollout iteration of the planner after ~20 s of compiling per
# phase; ~110 s per planner-row evaluation of 64 clips x 120 frames x 3 seeds; ~100 s for the
# ground truth. 100 iterations per row is far from converged: this is a plumbing-honest first
# table, not the paper's numbers. No physics rows (no working tracker yet), no optional rows.
base: default
iterations: 100        # per row; planner rows split 40/30/30 over Algorithm 2's phases
set:
  - planner_train.batch=32
  - planner_train.warmup=10
  - planner_train.log_every=5
  - planner_train.val_every=100
  - planner_train.ckpt_every=50
eval:
  n_clips: 2400        # the built-in set of 2,400 clips; the first 64 of its test split
  frames: 120
  seeds: 3
  iv_every: 10
  max_clips: 64        # R-precision needs batches of 32; Diversity (200 pairs) is left out
videos: 1
ours: ours
out_dir: runs/table_cpu
rows:
  - {name: CAMDM-style, group: Baselines, model: camdm}
  - {name: InterFormer-style, group: Baselines, model: interformer}
  - {name: ours, group: Ours}
  - {name: w/o L_inter, group: Losses, set: [loss.inter=0]}
  - {name: w/o L_foot, group: Losses, set: [loss.foot=0]}
  - {name: w/o L_prefix, group: Losses, set: [loss.prefix=0]}
  - {name: diffusion steps 2, group: Timesteps, set: [diffusion.steps=2]}
  - {name: non-canonical, group: Representation, set: [representation.canonical=false]}
  - {name: unconstrained, group: Text, text: false}
