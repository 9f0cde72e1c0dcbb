#!/usr/bin/env bash
# The data of the LeRobot peer baseline: our demonstrations of TASK (50, seeds 0..49, 72 px, as
# bench/reproduce.py collects them) and a LeRobot v3.0 export of the one camera VIEW, holding only
# the 45 episodes our rows train on (the split of ChunkDataModule: val_fraction 0.1, split_seed 0).
# Only those go to lerobot-train, so its statistics come from the same episodes as ours; exporting
# them, rather than passing --dataset.episodes, also avoids a lerobot 0.4.4 failure (Diffusion
# Policy's EpisodeAwareSampler then indexes past the subset: IndexError).
#
# Usage: bash bench/peers/lerobot/prepare.sh TASK VIEW WORK   (run with our venv in .venv, or PY=...)
#   writes WORK/data (HDF5, both cameras), WORK/train_episodes (links to the training episodes) and
#   WORK/lerobot_<VIEW>_train (the export). Existing parts are kept.
set -euo pipefail
task="$1"; view="$2"; work="$3"
root="$(cd "$(dirname "$0")/../../.." && pwd)"
py="${PY:-$root/.venv/bin/python}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" MUJOCO_GL="${MUJOCO_GL:-egl}"
mkdir -p "$work"
if [ ! -f "$work/data/meta.json" ]; then
  "$py" "$root/cli.py" collect --task "$task" --episodes 50 --out "$work/data" --image-size 72 --no-progress
fi
train=$("$py" -c "from maeselect.data.datamodule import split_episodes; print(*split_episodes(50, 0.1, 0)[0])")
mkdir -p "$work/train_episodes"
for i in $train; do
  f=$(printf 'episode_%06d.hdf5' "$i")
  ln -sfn "$(cd "$work/data" && pwd)/$f" "$work/train_episodes/$f"
done
out="$work/lerobot_${view}_train"
if [ ! -f "$out/meta/info.json" ]; then
  # no meta.json in the link folder: --fps gives the task's rate (50 Hz, as the data's meta.json)
  "$py" "$root/cli.py" export --format lerobot --data "$work/train_episodes" --out "$out" --cameras "$view" \
    --fps 50 --no-progress
fi
echo "$out: $(ls "$work/train_episodes" | wc -l) training episodes of $task, camera $view"
