# The paper's comparison (Table 2) and ablation (Table 3) rows on the built-in data, one H100:
#   humanx eval table --config configs/eval/table.yaml --out runs/table [--resume] [--report DIR]
# Every row trains `iterations` iterations at batch 64 (planner rows: the default config's
# 40/30/30 split over Algorithm 2's supervised / mixed / rollout phases; baselines: ground-truth
# history only), from the default planner preset. Rows whose resolved config is identical share
# one training ("ours" = diffusion steps 8 = the text row of Table 3). Contact-field sizes
# (1x1, 22x22) are not rows: the 6x6 field is fixed in humanx_jax/representation.py.
base: default
iterations: 1000
set:
  - planner_train.batch=64
  - planner_train.warmup=100
  - planner_train.log_every=50
  - planner_train.val_every=250
  - planner_train.ckpt_every=250
eval:
  n_clips: 2400      # the built-in set of 2,400 clips; its test split (249 interactions)
  frames: 120
  seeds: 20
  iv_every: 10
videos: 3
ours: ours
out_dir: runs/table
rows:
  - {name: CAMDM-style, group: Baselines, model: camdm}
  - {name: InterFormer-style, group: Baselines, model: interformer}
  - {name: ours, group: Ours}
  - {name: ours + physics, group: Ours, physics: true}
  - {name: "ours + physics, plain tracker", group: Ours, physics: true,
     tracker: runs/tracker_plain/checkpoints}
  - {name: w/o L_inter, group: Losses, set: [loss.inter=0]}
  - {name: w/o L_foot, group: Losses, set: [loss.foot=0]}
  - {name: w/o L_prefix, group: Losses, set: [loss.prefix=0]}
  - {name: diffusion steps 2, group: Timesteps, set: [diffusion.steps=2]}
  - {name: non-canonical, group: Representation, set: [representation.canonical=false]}
  - {name: unconstrained, group: Text, text: false}
  # As GPU time allows (`--optional`):
  - {name: diffusion steps 5, group: Timesteps, set: [diffusion.steps=5], optional: true}
  - {name: diffusion steps 10, group: Timesteps, set: [diffusion.steps=10], optional: true}
  - {name: "h=10, k=30", group: Horizon, optional: true,
     set: [representation.history=10, representation.future=30]}
  - {name: "h=20, k=20", group: Horizon, optional: true,
     set: [representation.history=20, representation.future=20]}
  - {name: CAMDM-style unconstrained, group: Text, model: camdm, text: false, optional: true}
  - {name: InterFormer-style unconstrained, group: Text, model: interformer, text: false,
     optional: true}
