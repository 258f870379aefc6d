#!/usr/bin/env bash
# Multi-GPU scaling of both training loops on one host (issue 7).
#
#   bash benchmarks/multi_gpu_scaling.sh [planner|tracker|all]      (default: all)
#
# Planner: `humanx train planner` for a fixed number of iterations per setting; each run writes
# RUN/throughput.json (iterations/s after compilation, validation and checkpoint writes excluded;
# compile time; devices; global batch). Weak scaling: the global batch is PER_DEVICE_BATCH * N.
# Strong scaling: the global batch is STRONG_BATCH at every N (empty STRONG_BATCH: skipped).
# MODES: "supervised" (phase 1 only: loss + update) and/or "rollout" (phase 3 only: the step also
# samples the model's own history, 8 DDPM steps with guidance, as Algorithm 2's later phases do).
# Tracker: `humanx bench train` (Brax PPO, env steps/s of steady epochs) with tracker.devices=N
# and num_envs, batch_size and epoch_steps scaled by N (weak scaling).
#
# One JSON per setting and summary.json / summary.md in $OUT (default /tmp/multi_gpu_scaling):
# scaling efficiency at N = (throughput at N) / (N * throughput at 1), throughput in samples/s
# (planner) or env steps/s (tracker); bars of issue 7: >= 0.85 at 2 GPUs, >= 0.75 at 4.
#
# On the device tool, carry ["runs/data"] (the text-embedding cache, so no encoder is needed
# there). Each planner run costs start-up + compile (~1 min) + the timed iterations, so split the
# work over calls of at most 10 minutes; the summary covers the JSONs of one $OUT:
#   MODES=supervised bash benchmarks/multi_gpu_scaling.sh planner
#   MODES=rollout bash benchmarks/multi_gpu_scaling.sh planner
#   bash benchmarks/multi_gpu_scaling.sh tracker
# CPU smoke test of the planner part (4 virtual devices; the numbers mean nothing):
#   XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu CONFIG=tiny CLIPS=24 \
#   PER_DEVICE_BATCH=2 STRONG_BATCH=4 ITERS=30 MODES=supervised \
#   bash benchmarks/multi_gpu_scaling.sh planner
set -u
PART=${1:-all}
OUT=${OUT:-/tmp/multi_gpu_scaling}
WORK=${WORK:-/tmp/multi_gpu_work}
DEVICES=${DEVICES:-"1 2 4"}
CONFIG=${CONFIG:-default}
PER_DEVICE_BATCH=${PER_DEVICE_BATCH:-256}
STRONG_BATCH=${STRONG_BATCH-256}
ITERS=${ITERS:-450}
MODES=${MODES:-"supervised rollout"}
CLIPS=${CLIPS:-120}
PLANNER_SET=${PLANNER_SET:-}      # extra planner overrides, e.g. "denoiser.dtype=bfloat16"
TRACKER_CONFIG=${TRACKER_CONFIG:-default}
TRACKER_EPOCHS=${TRACKER_EPOCHS:-2}
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
HX="python3 -m humanx_jax.cli"
mkdir -p "$OUT" "$WORK"

if command -v nvidia-smi >/dev/null 2>&1; then
  nvidia-smi --query-gpu=index,name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpus.txt"
  nvidia-smi topo -m >> "$OUT/gpus.txt" 2>&1
fi
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee "$OUT/jax.txt"

# wrap RAW into OUT/NAME.json with the setting's labels and one throughput figure
record() {  # name part scaling mode devices raw_json python_expr_for_throughput unit
  python3 - "$@" <<'EOF'
import json, sys
name, part, scaling, mode, devices, raw, expr, unit, out = sys.argv[1:10]
r = json.load(open(raw))
row = {"name": name, "part": part, "scaling": scaling, "mode": mode, "devices": int(devices),
       "throughput": eval(expr, {}, {"r": r}), "unit": unit, "raw": r}
json.dump(row, open(f"{out}/{name}.json", "w"), indent=1)
print(f"{name}: {row['throughput']} {unit}", flush=True)
EOF
}

planner_run() {  # name devices global_batch mode scaling
  local name=$1 n=$2 b=$3 mode=$4 scaling=$5 ph extra=() kv
  if [ "$mode" = supervised ]; then ph="[$ITERS,0,0]"; else ph="[0,0,$ITERS]"; fi
  for kv in $PLANNER_SET; do extra+=(--set "$kv"); done
  rm -rf "${WORK:?}/$name"
  $HX train planner --config "$CONFIG" --data "$WORK/synth" --out "$WORK/$name" \
    --set planner_train.devices="$n" --set planner_train.batch="$b" \
    --set "planner_train.phase_steps=$ph" --set planner_train.val_every=100000000 \
    --set planner_train.ckpt_every=100000000 "${extra[@]}" > "$OUT/$name.log" 2>&1 \
    || { echo "$name failed:"; tail -5 "$OUT/$name.log"; return 0; }
  grep -h "data-parallel" "$OUT/$name.log"
  record "$name" planner "$scaling" "$mode" "$n" "$WORK/$name/throughput.json" \
    'r["samples_per_s"]' samples/s "$OUT"
}

if [ "$PART" = planner ] || [ "$PART" = all ]; then
  [ -f "$WORK/synth/index.json" ] || $HX data synth --out "$WORK/synth" --n "$CLIPS" > "$OUT/synth.log" 2>&1
  for mode in $MODES; do
    for n in $DEVICES; do
      planner_run "planner_weak_${mode}_d$n" "$n" $((PER_DEVICE_BATCH * n)) "$mode" weak
    done
    if [ -n "$STRONG_BATCH" ]; then
      for n in $DEVICES; do
        name="planner_strong_${mode}_d$n"
        if [ "$n" = 1 ] && [ "$STRONG_BATCH" = "$PER_DEVICE_BATCH" ] && [ -f "$OUT/planner_weak_${mode}_d1.json" ]; then
          python3 -c "import json,sys; r=json.load(open(sys.argv[1])); r.update(name=sys.argv[2], scaling='strong'); json.dump(r, open(sys.argv[3],'w'), indent=1)" \
            "$OUT/planner_weak_${mode}_d1.json" "$name" "$OUT/$name.json"
        elif [ $((STRONG_BATCH % n)) = 0 ]; then
          planner_run "$name" "$n" "$STRONG_BATCH" "$mode" strong
        fi
      done
    fi
  done
fi

if [ "$PART" = tracker ] || [ "$PART" = all ]; then
  read -r ENVS BATCH EPOCH < <(python3 -c "
from humanx_jax.config import load_config
t = load_config('$TRACKER_CONFIG').tracker; print(t.num_envs, t.batch_size, t.epoch_steps)")
  for n in $DEVICES; do
    name="tracker_weak_ppo_d$n"
    $HX bench train --config "$TRACKER_CONFIG" --epochs "$TRACKER_EPOCHS" --json "$WORK/$name.raw.json" \
      --set tracker.devices="$n" --set tracker.num_envs=$((ENVS * n)) \
      --set tracker.batch_size=$((BATCH * n)) --set tracker.epoch_steps=$((EPOCH * n)) \
      > "$OUT/$name.log" 2>&1 || { echo "$name failed:"; tail -5 "$OUT/$name.log"; continue; }
    record "$name" tracker weak ppo "$n" "$WORK/$name.raw.json" 'r["sps_steady"]' env_steps/s "$OUT"
  done
fi

python3 - "$OUT" <<'EOF'
import glob, json, os, sys
out = sys.argv[1]
rows = [json.load(open(p)) for p in sorted(glob.glob(os.path.join(out, "*_d*.json")))]
bars = {2: 0.85, 4: 0.75}
groups = {}
for r in rows:
    groups.setdefault((r["part"], r["scaling"], r["mode"]), {})[r["devices"]] = r
summary, lines = [], ["| part | scaling | mode | GPUs | global batch / envs | throughput | efficiency | bar |",
                      "|---|---|---|---|---|---|---|---|"]
for (part, scaling, mode), by_n in sorted(groups.items()):
    base = by_n.get(1)
    for n, r in sorted(by_n.items()):
        ok = base and base["throughput"] and r["throughput"] is not None
        eff = r["throughput"] / (n * base["throughput"]) if ok else None
        raw = r["raw"]
        size = raw.get("global_batch", raw.get("num_envs"))
        item = {"part": part, "scaling": scaling, "mode": mode, "devices": n, "size": size,
                "throughput": r["throughput"], "unit": r["unit"], "efficiency": eff,
                "bar": bars.get(n), "meets_bar": None if eff is None or n not in bars else eff >= bars[n],
                "device": raw.get("device_kind", raw.get("device")),
                "compile_s": raw.get("compile_s")}
        if part == "planner":
            item["iterations_per_s"] = raw["iterations_per_s"]
        summary.append(item)
        thr = "-" if r["throughput"] is None else f"{r['throughput']:.1f}"
        lines.append(f"| {part} | {scaling} | {mode} | {n} | {size} | {thr} {r['unit']} | "
                     + (f"{eff:.3f}" if eff is not None else "-") + " | "
                     + (f">= {bars[n]}" if n in bars else "-") + " |")
json.dump(summary, open(os.path.join(out, "summary.json"), "w"), indent=1)
open(os.path.join(out, "summary.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
EOF
