#!/usr/bin/env bash
# Makes the MAE-Select policy scripts/demo.py evaluates beside the one it trains
# (demo_policy/mae_select_box_in_bin.ckpt). One thread, about an hour on an idle core:
#   OMP_NUM_THREADS=1 bash demo_policy/make.sh WORK_DIR [COMMIT]
# WORK_DIR receives the source of COMMIT (default HEAD; a snapshot, so that edits to the checkout
# during the hour cannot reach the run), the demonstrations, the runs and their logs. Then
#   .venv/bin/python demo_policy/slim.py WORK_DIR/runs/policy_logs/lightning_logs/version_0/checkpoints/last.ckpt
# writes the committed file (weights, EMA weights and statistics; no optimiser state).
set -euo pipefail
WORK=${1:?usage: bash demo_policy/make.sh WORK_DIR [COMMIT]}
COMMIT=${2:-HEAD}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PY:-$ROOT/.venv/bin/python}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} WANDB_MODE=offline MUJOCO_GL=${MUJOCO_GL:-egl}
mkdir -p "$WORK/src"
git -C "$ROOT" archive "$COMMIT" | tar -x -C "$WORK/src"
git -C "$ROOT" rev-parse "$COMMIT" > "$WORK/src/COMMIT"
SRC=$WORK/src
cd "$WORK"
$PY "$SRC/cli.py" collect --task box_in_bin --episodes 50 --out data/box_in_bin --image-size 72 --workers 1
$PY "$SRC/cli.py" fit --config "$SRC/configs/mae/box_in_bin.yaml" --config "$SRC/configs/mae/cpu.yaml" \
    --config "$SRC/demo_policy/mae_size.yaml" --trainer.logger=lightning.pytorch.loggers.CSVLogger \
    --trainer.logger.save_dir=runs/mae_logs
$PY "$SRC/cli.py" fit --config "$SRC/configs/box_in_bin_mae_select.yaml" --config "$SRC/configs/cpu.yaml" \
    --config "$SRC/demo_policy/policy_size.yaml" --model.init_args.mae_ckpt=runs/mae/box_in_bin/last.ckpt \
    --trainer.logger=lightning.pytorch.loggers.CSVLogger --trainer.logger.save_dir=runs/policy_logs
