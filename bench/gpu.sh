#!/usr/bin/env bash
# Issue 19 item 4: one call on one GPU, within 9 minutes, measures and writes to JSON
#   1. training samples/s per method (DP, MAE-Diffusion, MAE-Select, ACT, MAE-ACT) at the paper size
#      through a real trainer.fit in bf16 mixed precision, with DataLoader workers and pinned memory
#      (train_speed.json);
#   2. the MV-MAE pretraining step at both sizes, bf16 autocast as well (mae_speed.json);
#   3. inference latency per chunk against the chunk's duration, the loader and the evaluation split,
#      with the policy on the GPU (perf.json);
#   4. a medium-size MAE-Select against each fixed camera on box_in_bin, trained and evaluated
#      (bench/repro_gpu.yaml; repro_box_in_bin.json, BENCHMARKS_gpu.md);
# then gpu.json: the GPU's name, every step's exit status and wall time, and the comparison.
# Run from the repository root on a machine with one CUDA GPU, after `make setup`:
#     bash bench/gpu.sh                 # results in bench/results/gpu/
#     bash bench/gpu.sh --tiny          # every step at a toy size on the CPU (tests/bench/test_gpu_sh.py)
# OUT (results) and WORK (data, runs) may be set in the environment. Each step has its own time limit,
# so a slow step cannot eat the others' share; a step that fails or times out is recorded in
# steps.jsonl and gpu.json (exit status 124: timed out) and the next one still runs.
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl} WANDB_MODE=offline
TINY=0
case "${1:-}" in
  --tiny) TINY=1 ;;
  "") ;;
  *) echo "usage: bash bench/gpu.sh [--tiny]" >&2; exit 2 ;;
esac
if [ "$TINY" = 1 ]; then
  OUT=${OUT:-$(mktemp -d)/results}
  WORK=${WORK:-$(mktemp -d)}
  DEVICE=cpu
  SIZE=bench/repro_gpu_tiny.yaml
  SPEED=(--size tiny --device cpu --steps 2 --warmup 1 --workers 1 --episodes 2 --collect-workers 1)
  LIMITS=(900 0 0 900)   # speed, mae_speed, perf, medium (0: skipped: both are CPU benchmarks already)
else
  "$PY" -c "import torch; assert torch.cuda.is_available(), 'bench/gpu.sh needs a CUDA GPU'" || exit 1
  OUT=${OUT:-bench/results/gpu}
  WORK=${WORK:-repro_gpu}
  DEVICE=cuda
  SIZE=bench/repro_gpu.yaml
  SPEED=(--size paper --device cuda --steps 20 --warmup 5 --workers 4 --episodes 4 --collect-workers 8)
  LIMITS=(120 45 100 240)
fi
mkdir -p "$OUT"
: > "$OUT/steps.jsonl"
start=$(date +%s)

step() {  # step NAME LIMIT_S COMMAND...: run it with its limit, log to OUT/NAME.log, record its status
  local name=$1 limit=$2 t0 rc
  shift 2
  if [ "$limit" = 0 ]; then return 0; fi
  t0=$(date +%s)
  timeout "$limit" "$@" > "$OUT/$name.log" 2>&1
  rc=$?
  printf '{"step": "%s", "rc": %d, "wall_s": %d, "limit_s": %d}\n' "$name" "$rc" "$(( $(date +%s) - t0 ))" \
    "$limit" >> "$OUT/steps.jsonl"
  echo "bench/gpu.sh: $name rc=$rc in $(( $(date +%s) - t0 )) s (log $OUT/$name.log)"
}

step train_speed "${LIMITS[0]}" "$PY" -m bench gpu_run speed "${SPEED[@]}" --precision bf16-mixed \
  --out "$OUT/train_speed.json"
step mae_speed "${LIMITS[1]}" "$PY" -m bench mae_speed --device "$DEVICE" --out "$OUT/mae_speed.json"
step perf "${LIMITS[2]}" "$PY" -m bench perf --paper --device "$DEVICE" --batch-paper 32 --out "$OUT/perf.json"
# box_in_bin's cameras are top and left (configs/box_in_bin_mae_select.yaml).
step medium "${LIMITS[3]}" "$PY" -m bench reproduce --task box_in_bin --size "$SIZE" --results "$OUT" \
  --work "$WORK" --rows mae_select,mae_diffusion_top,mae_diffusion_left --fresh \
  --benchmarks "$OUT/BENCHMARKS_gpu.md"
"$PY" -m bench gpu_run summary --out "$OUT"
rc=$?
echo "bench/gpu.sh: $(( $(date +%s) - start )) s; results in $OUT (gpu.json)"
exit $rc
