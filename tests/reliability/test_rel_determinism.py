"""Determinism (issue 8, item 3): the same seed gives the same first-epoch losses, through the
Lightning CLI and the experiment configs (MAE-Select and MV-MAE pretraining), whatever the number of
DataLoader workers; another seed gives other losses. The same checkpoint evaluated twice by
``python cli.py eval`` gives the same per-episode results.

Also relied on (not repeated here): tests/eval/test_eval_rollout.py::
test_same_policy_and_seeds_give_the_same_episodes (the loop is a function of the seeds) and
tests/eval/test_eval_checkpoint_policy.py::test_mae_select_checkpoint_policy_through_the_loop (the
real CheckpointPolicy repeats its episodes).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rel_parts import CROP, FRAME

import cli
from maeselect.train import build_cli

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
pytestmark = pytest.mark.filterwarnings("ignore:LightningCLI.s args parameter")
EXPERIMENTS = {
    "mae_select": [CONFIGS / "box_in_bin_mae_select.yaml", CONFIGS / "cpu.yaml"],
    "mv_mae": [CONFIGS / "mae" / "box_in_bin.yaml", CONFIGS / "mae" / "cpu.yaml"],
}


def first_epoch_losses(configs: list[Path], data_dir: Path, out: Path, *args: str) -> list[float]:
    out.mkdir(parents=True)
    overlay = out / "overlay.yaml"
    overlay.write_text(f"""
trainer:
  max_epochs: 1
  limit_train_batches: 3
  limit_val_batches: 0
  logger: false
  enable_checkpointing: false
  enable_progress_bar: false
  enable_model_summary: false
  default_root_dir: {out}
  callbacks:
  - class_path: rel_parts.StepLosses
    init_args: {{out: {out}}}
data:
  init_args: {{data_dir: {data_dir}, image_size: {FRAME}, crop_size: {CROP}, batch_size: 8}}
""")
    argv = ["fit"]
    for c in [*configs, overlay]:
        argv += ["--config", str(c)]
    if "box_in_bin.yaml" in str(configs[0]):  # the MV-MAE's input side is set in its own options
        argv += [f"--model.init_args.mae.init_args.image_size={CROP}"]
    build_cli([*argv, *args])
    steps = json.loads((out / "losses_rank0.json").read_text())
    assert len(steps) == 3
    return [s["loss"] for s in steps]


@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
def test_same_seed_same_first_epoch_losses(experiment, bin40, tmp_path):
    configs = EXPERIMENTS[experiment]
    a = first_epoch_losses(configs, bin40, tmp_path / "a")  # seed_everything: 0 in the config
    b = first_epoch_losses(configs, bin40, tmp_path / "b")
    assert a == b  # bit-identical on the same machine
    workers = first_epoch_losses(configs, bin40, tmp_path / "w", "--data.init_args.num_workers=2")
    assert workers == a  # batch order and crops do not depend on the DataLoader workers
    other = first_epoch_losses(configs, bin40, tmp_path / "c", "--seed_everything=1")
    assert all(x != y for x, y in zip(other, a, strict=True))


def test_same_checkpoint_same_episodes(policy_ckpt, tmp_path, capsys):
    runs = []
    for name in ("a", "b"):
        argv = ["eval", "--ckpt_path", str(policy_ckpt), "--episodes", "2", "--out", str(tmp_path / name),
                "--no-progress"]
        assert cli.main(argv) == 0, capsys.readouterr().err
        report = json.loads((tmp_path / name / "eval.json").read_text())
        runs.append([{k: v for k, v in e.items() if k not in ("wall_time_s", "timing")}
                     for e in report["episodes"]])
    assert runs[0] == runs[1]
    assert [e["seed"] for e in runs[0]] == [100000, 100001]
    assert all(len(v) == 1 for e in runs[0] for v in e["views"])  # MAE-Select: one camera a chunk
