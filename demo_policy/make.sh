#!/usr/bin/env bash
# Makes demo_policy/mae_select_box_in_bin.ckpt, the MAE-Select policy scripts/demo.py evaluates beside
# the one it trains. One thread, about an hour on an idle core. Run from the repository root:
#   OMP_NUM_THREADS=1 bash demo_policy/make.sh /tmp/demo_make
# WORK (first argument) receives the data, the runs and the logs; the checkpoint is then slimmed into
# demo_policy/ by demo_policy/slim.py.
set -euo pipefail
WORK=${1:?usage: bash demo_policy/make.sh WORK_DIR}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PY:-$ROOT/.venv/bin/python}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} WANDB_MODE=offline MUJOCO_GL=${MUJOCO_GL:-egl}
mkdir -p "$WORK" && cd "$WORK"
$PY "$ROOT/cli.py" collect --task box_in_bin --episodes 50 --out data/box_in_bin --image-size 72 --workers 1
$PY "$ROOT/cli.py" fit --config "$ROOT/configs/mae/box_in_bin.yaml" --config "$ROOT/configs/mae/cpu.yaml" \
    --config "$ROOT/demo_policy/mae_size.yaml" --trainer.logger=lightning.pytorch.loggers.CSVLogger \
    --trainer.logger.save_dir=runs/mae_logs
$PY "$ROOT/cli.py" fit --config "$ROOT/configs/box_in_bin_mae_select.yaml" --config "$ROOT/configs/cpu.yaml" \
    --config "$ROOT/demo_policy/policy_size.yaml" --model.init_args.mae_ckpt=runs/mae/box_in_bin/last.ckpt \
    --trainer.logger=lightning.pytorch.loggers.CSVLogger --trainer.logger.save_dir=runs/policy_logs \
    --trainer.default_root_dir=runs/policy
