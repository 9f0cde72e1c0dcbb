# The two commands of the README: `make demo` and `make test`. Each sets up .venv on its own.
PY      ?= python3.11
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export MUJOCO_GL ?= egl
export WANDB_MODE ?= offline

.PHONY: setup test test-all demo lint bench clean peers

# (Re)create the virtualenv when it is missing or pyproject.toml changed. One pip command resolves
# everything (gym-aloha caps mujoco and dm-control; torch/torchvision are pinned in pyproject.toml).
$(STAMP): pyproject.toml scripts/system_deps.sh
	bash scripts/system_deps.sh
	test -x $(BIN)/python || $(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" --timeout=900

test-all: $(STAMP)
	$(BIN)/python -m pytest -q --timeout=1800

demo: $(STAMP)
	$(BIN)/python scripts/demo.py

# The LeRobot peer venv (lerobot 0.4.4 with its own torch 2.10.0; about 6 GB), used by the slow test
# tests/bench/test_lerobot_peer.py and the scripts in bench/peers/lerobot/. Not part of `make test`.
peers:
	bash bench/peers/lerobot/build.sh

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) runs demo_out .pytest_cache
