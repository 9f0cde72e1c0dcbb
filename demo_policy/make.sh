#!/usr/bin/env bash
# Makes the policy scripts/demo.py evaluates beside the one it trains
# (demo_policy/dp_select_box_in_cabinet.ckpt): DP-Select on box_in_cabinet, a Diffusion Policy per
# camera (top, left) trained on its camera alone, composed under a fresh viewpoint selector that then
# trains on closed-loop episodes (credit: what the episode gained after each choice). About 25
# minutes on two cores:
#   bash demo_policy/make.sh WORK_DIR [COMMIT]
# WORK_DIR receives the source of COMMIT (default HEAD; a snapshot, so that edits to the checkout
# during the run cannot reach it), the demonstrations, the runs and their logs; the last step
# writes demo_policy/dp_select_box_in_cabinet.ckpt of the checkout (weights, EMA weights and
# statistics; no optimiser state).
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
$PY "$SRC/cli.py" collect --task box_in_cabinet --episodes 50 --out data/box_in_cabinet --image-size 72 --workers 2
for cam in top left; do  # the two cameras side by side, one thread each
  $PY "$SRC/cli.py" fit --config "$SRC/configs/box_in_cabinet_dp.yaml" --config "$SRC/configs/cpu.yaml" \
      --config "$SRC/demo_policy/policy_size.yaml" --data.init_args.data_dir=data/box_in_cabinet \
      "--model.init_args.views=[$cam]" --trainer.logger=lightning.pytorch.loggers.CSVLogger \
      --trainer.logger.save_dir=runs/dp_$cam --trainer.logger.version=0 > "fit_$cam.txt" 2>&1 &
done
wait
last() { find "runs/dp_$1" -path "*/version_0/checkpoints/last.ckpt" | head -n 1; }
(cd "$SRC" && $PY -m bench compose_select --ckpt "top=$WORK/$(last top)" --ckpt "left=$WORK/$(last left)" \
    --out "$WORK/composed/dp_select_composed.ckpt")
(cd "$SRC" && $PY -m bench selector_rollouts --ckpt "$WORK/composed/dp_select_composed.ckpt" --credit after \
    --work "$WORK/selector")
$PY "$ROOT/demo_policy/slim.py" "$WORK/composed/selector_rollouts_dp_select_composed_after.ckpt" \
    "$ROOT/demo_policy/dp_select_box_in_cabinet.ckpt"
