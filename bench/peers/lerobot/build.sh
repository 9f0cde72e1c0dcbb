#!/usr/bin/env bash
# Build the LeRobot peer environment in bench/peers/lerobot/.venv (about 6 GB; kept out of `make test`).
#
# lerobot 0.4.4 is the newest release that runs on Python 3.11; it pins torch < 2.11 and
# torchvision < 0.26, so this venv gets its own torch (2.10.0 / 0.25.0), resolved together with
# lerobot in ONE pip command so that pip never picks a torch of its own. Plain PyPI torch 2.10.0 is
# the CUDA build (with its nvidia-* wheels): large, but it runs on the CPU too. mujoco (the pin of
# our own venv) lets bench/peers/lerobot/evaluate.py run a LeRobot policy in maeselect's simulator.
# Usage: bash bench/peers/lerobot/build.sh   (or `make peers`)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
py="${PY:-python3.11}"
venv="$here/.venv"
stamp="$venv/.installed"
if [ -f "$stamp" ] && [ "$stamp" -nt "$here/build.sh" ]; then
  echo "peer venv up to date: $venv"; exit 0
fi
test -x "$venv/bin/python" || "$py" -m venv "$venv"
"$venv/bin/python" -m pip install -q --upgrade pip
"$venv/bin/python" -m pip install \
  "lerobot==0.4.4" "torch==2.10.0" "torchvision==0.25.0" "pytest>=8" "h5py>=3.10" "mujoco==3.8.1"
"$venv/bin/python" -c "import lerobot, torch, torchvision; print('lerobot', lerobot.__version__ if hasattr(lerobot, '__version__') else '0.4.4', 'torch', torch.__version__, 'torchvision', torchvision.__version__)"
touch "$stamp"
