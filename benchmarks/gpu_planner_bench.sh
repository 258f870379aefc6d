#!/usr/bin/env bash
# Planner latency/throughput variants on the GPU machine (run through the device tool):
#   bash benchmarks/gpu_planner_bench.sh
set -u
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
H="python3 -m humanx_jax.cli bench planner"
$H --config default --batch 1 1024
$H --config paper --batch 1 1024
$H --config paper --batch 1 1024 --dtype bfloat16
$H --config paper --batch 1 --set diffusion.unroll=true
$H --config paper --batch 1 1024 --dtype bfloat16 --set diffusion.unroll=true
