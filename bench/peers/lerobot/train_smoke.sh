#!/usr/bin/env bash
# CPU throughput of LeRobot's own ACT and Diffusion Policy (default sizes) on a maeselect export,
# one thread, a few optimizer steps each. This is a smoke run and a speed figure, not the peer
# baseline of issue 20 (that needs training to our rows' budget and an evaluation adapter).
# Usage: bash bench/peers/lerobot/train_smoke.sh EXPORT_DIR [STEPS]
#   EXPORT_DIR: made by `python cli.py export --format lerobot --data DIR --out EXPORT_DIR`.
# The log lines "updt_s" (seconds an optimizer step) and "data_s" give the figures.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
export_dir="$(cd "$1" && pwd)"
steps="${2:-30}"
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
common=(--dataset.repo_id="maeselect/$(basename "$export_dir")" --dataset.root="$export_dir"
        --dataset.video_backend=pyav --policy.device=cpu --policy.push_to_hub=false
        --policy.pretrained_backbone_weights=null --steps="$steps" --batch_size=8 --num_workers=0
        --wandb.enable=false --log_freq=10 --save_checkpoint=false --eval_freq=0)
out="$(mktemp -d)"
"$here/.venv/bin/lerobot-train" "${common[@]}" --policy.type=act --output_dir="$out/act" 2>&1 | grep "updt_s" || true
# Diffusion's default crop (84x84) is larger than small exported frames: crop a little inside them.
"$here/.venv/bin/lerobot-train" "${common[@]}" --policy.type=diffusion --policy.crop_shape='[28,28]' \
  --output_dir="$out/dp" 2>&1 | grep "updt_s" || true
rm -rf "$out"
