#!/usr/bin/env bash
# Train LeRobot's own ACT or Diffusion Policy with `lerobot-train` at the CPU size and budget of our
# bench/reproduce.py rows (issue 20, item 4): chunk 20 executed whole, batch 32, 3380 optimizer steps
# (our 10 epochs of 45 training episodes), lr 1e-3 (configs/cpu.yaml), our 45 training episodes.
#
# Usage: bash bench/peers/lerobot/train.sh act|dp EXPORT_DIR OUT_DIR [STEPS] [EPISODES]
#   EXPORT_DIR: `python cli.py export --format lerobot --data DATA --out EXPORT_DIR --cameras front`
#               (LeRobot uses every camera of a dataset: export the one camera the row uses).
#   OUT_DIR:    lerobot-train's output folder; checkpoints land in OUT_DIR/checkpoints/<step>.
#   STEPS:      optimizer steps (default 3380, the budget of our phone_on_base rows).
#   EPISODES:   episode indices to train on, '[0,1,3,...]' (default: all). Diffusion Policy fails
#               with it in lerobot 0.4.4 (its EpisodeAwareSampler indexes the whole dataset: IndexError),
#               so export only the training episodes instead (see docs/lerobot.md).
#   SAVE_FREQ (environment): checkpoint every this many steps (default STEPS / 4).
#   LR (environment): the learning rate, backbone included (default 1e-3, our CPU size's).
# An OUT_DIR that already holds a checkpoint is resumed (`--resume=true`), so a run cut short goes on.
#
# Sizes: ACT as configs/decoders/act.yaml under configs/cpu.yaml (width 64, 4 heads, ffn 128, 4
# encoder layers, 2 decoder layers, 4 VAE encoder layers, latent 32); Diffusion Policy's U-Net
# down_dims [64, 128] (horizon 20 must be a multiple of 2^len(down_dims)), step embedding 64, one
# observation step (our DP sees one frame), DDIM with 10 inference steps as ours, the 64 px centre
# crop of our rows (no random crop, as configs/cpu.yaml). Everything else is LeRobot's default: the
# full ResNet-18 (ours cuts it after stage 2), epsilon prediction, LeRobot's losses, grad clipping
# and normalisation, its video backend (torchcodec: 0.2 ms a 72 px AV1 frame here). No pretrained
# ResNet: this machine cannot download it.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
policy="$1"; export_dir="$(cd "$2" && pwd)"; out="$3"; steps="${4:-3380}"; episodes="${5:-}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" HF_HUB_OFFLINE=1
train="$here/.venv/bin/lerobot-train"
if [ -d "$out/checkpoints/last" ]; then
  exec "$train" --config_path="$out/checkpoints/last/pretrained_model/train_config.json" --resume=true
fi
if [ -e "$out" ]; then
  echo "$out exists but holds no checkpoint to resume (checkpoints/last); remove it or choose another OUT_DIR" >&2
  exit 2
fi
common=(--dataset.repo_id="maeselect/$(basename "$export_dir")" --dataset.root="$export_dir"
        --dataset.image_transforms.enable=false
        --policy.device=cpu --policy.push_to_hub=false --policy.pretrained_backbone_weights=null
        --steps="$steps" --batch_size=32 --num_workers=0 --seed=0 --wandb.enable=false
        --log_freq=20 --save_freq="${SAVE_FREQ:-$(( (steps + 3) / 4 ))}" --eval_freq=0 --output_dir="$out")
if [ -n "$episodes" ]; then common+=(--dataset.episodes="$episodes"); fi
case "$policy" in
  act)
    exec "$train" "${common[@]}" --policy.type=act --policy.dim_model=64 --policy.n_heads=4 \
      --policy.dim_feedforward=128 --policy.n_encoder_layers=4 --policy.n_decoder_layers=2 \
      --policy.n_vae_encoder_layers=4 --policy.latent_dim=32 --policy.kl_weight=10 \
      --policy.chunk_size=20 --policy.n_action_steps=20 \
      --policy.optimizer_lr="${LR:-1e-3}" --policy.optimizer_lr_backbone="${LR:-1e-3}" ;;
  dp)
    exec "$train" "${common[@]}" --policy.type=diffusion --policy.n_obs_steps=1 --policy.horizon=20 \
      --policy.n_action_steps=20 --policy.drop_n_last_frames=0 --policy.down_dims='[64,128]' \
      --policy.diffusion_step_embed_dim=64 --policy.crop_shape='[64,64]' --policy.crop_is_random=false \
      --policy.noise_scheduler_type=DDIM --policy.num_inference_steps=10 \
      --policy.optimizer_lr="${LR:-1e-3}" --policy.scheduler_warmup_steps=10 ;;
  *) echo "policy must be act or dp; got '$policy'" >&2; exit 2 ;;
esac
