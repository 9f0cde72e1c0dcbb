#!/usr/bin/env bash
# Issue 7 item 5: the performance figures at the paper size on one GPU, in under 8 minutes.
# Run from the repository root on a machine with one CUDA GPU, after `make setup`:
#     bash bench/gpu.sh
# Writes bench/results/{perf,policy_speed,mae_speed}_gpu.json, each naming the GPU; then
# `python bench/report.py` prints them with the CPU tables. Each step has its own time limit so a
# slow step cannot eat the others' share of the 8 minutes.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl} WANDB_MODE=offline
"$PY" -c "import torch; assert torch.cuda.is_available(), 'bench/gpu.sh needs a CUDA GPU'; print(torch.cuda.get_device_name(0))"
start=$(date +%s)
# Training samples/s and latency at both sizes (paper size at batch 32, the paper's batch).
timeout 200 "$PY" bench/policy_speed.py --device cuda --batch 32 --steps 10 --latency-reps 20 \
  --out bench/results/policy_speed_gpu.json
# MV-MAE pretraining step at the paper size (batch 64) and the CPU size, bf16 autocast as well.
timeout 120 "$PY" bench/mae_speed.py --device cuda --out bench/results/mae_speed_gpu.json
# Loader / consumption, the evaluation split and the render saving with the policy on the GPU.
timeout 150 "$PY" bench/perf.py --paper --device cuda --batch-paper 32 --out bench/results/perf_gpu.json
echo "bench/gpu.sh: $(( $(date +%s) - start )) s"
