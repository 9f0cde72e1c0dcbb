"""Several processes (issue 8, item 2): ``python cli.py fit ... --trainer.devices 2 --trainer.strategy ddp
--trainer.accelerator cpu`` (gloo) trains MAE-Select across its stage switch, and the MV-MAE
pretraining module, in two real processes.

Checked: both ranks train on disjoint shards of the data, their weights stay bit-identical (the
selector included: DDP registers only the parameters that require grad when it wraps the model, and the
selector is frozen then, so PolicyModule averages its gradients itself), the stage switch happens on
both, the closed-loop evaluation runs on rank zero only, and rank zero alone writes logs and checkpoints.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import torch
from rel_parts import CROP, FRAME

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
DDP = ["--trainer.devices", "2", "--trainer.strategy", "ddp", "--trainer.accelerator", "cpu"]


def overlay(root: Path, data_dir: Path, callbacks: list[dict], extra: str = "") -> Path:
    """A config overlay: short run, CSV logs under ``root``, the given callbacks, 40 px data cropped to 32."""
    cbs = "\n".join(f"  - {json.dumps(cb)}" for cb in callbacks)
    text = f"""
trainer:
  max_epochs: 2
  limit_train_batches: 2
  limit_val_batches: 1
  num_sanity_val_steps: 0
  log_every_n_steps: 1
  enable_progress_bar: false
  default_root_dir: {root}
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args: {{save_dir: {root}, name: logs}}
  callbacks:
{cbs}
data:
  init_args: {{data_dir: {data_dir}, image_size: {FRAME}, crop_size: {CROP}, batch_size: 8}}
{extra}"""
    path = root / "overlay.yaml"
    root.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def run_fit(root: Path, configs: list[Path], *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), str(ROOT)]),
               OMP_NUM_THREADS="1", WANDB_MODE="offline")
    cmd = [sys.executable, str(ROOT / "cli.py"), "fit"]
    for c in configs:
        cmd += ["--config", str(c)]
    rc = subprocess.run([*cmd, *DDP, *args], cwd=root, env=env, capture_output=True, text=True, timeout=400)
    assert rc.returncode == 0, rc.stdout[-2000:] + rc.stderr[-4000:]
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in rc.stderr, "did not run in two processes"
    return rc


def probes(root: Path) -> list[dict]:
    out = [json.loads((root / f"probe_rank{r}.json").read_text()) for r in (0, 1)]
    for rank, p in enumerate(out):
        assert (p["world_size"], p["global_rank"]) == (2, rank)
        assert (p["sampler"], p["num_replicas"], p["rank_of_sampler"]) == ("EpochShuffleSampler", 2, rank)
        assert p["batches"] == 4  # 2 epochs x limit_train_batches on every rank
    # Each rank's shard of an epoch is its own: no sample is trained on twice within an epoch.
    for epoch in (0, 1):
        seen = [{(e, t) for ep, e, t in p["samples"] if ep == epoch} for p in out]
        assert seen[0] and seen[1] and not seen[0] & seen[1]
    return out


def metrics(root: Path) -> list[dict]:
    files = list((root / "logs").rglob("metrics.csv"))
    assert len(files) == 1, files  # rank zero alone logs
    with files[0].open() as f:
        return list(csv.DictReader(f))


def test_ddp_two_processes_train_mae_select_through_the_stage_switch(bin40, tmp_path):
    callbacks = [
        {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
         "init_args": {"dirpath": str(tmp_path / "ck"), "save_last": True, "every_n_epochs": 1}},
        {"class_path": "maeselect.eval.callback.EvalCallback",
         "init_args": {"every_n_epochs": 2, "episodes": 1, "out_dir": str(tmp_path / "eval")}},
        {"class_path": "rel_parts.RankProbe", "init_args": {"out": str(tmp_path)}},
        {"class_path": "rel_parts.StepLosses", "init_args": {"out": str(tmp_path)}},
    ]
    cfg = overlay(tmp_path, bin40, callbacks)
    run_fit(tmp_path, [CONFIGS / "box_in_bin_mae_select.yaml", CONFIGS / "cpu.yaml", cfg])

    rank0, rank1 = probes(tmp_path)
    assert rank0["digests"] == rank1["digests"], "the ranks' weights drifted apart"
    assert rank0["digests_at_start"] == rank1["digests_at_start"]
    trained = ("observation", "decoder", "selector")
    assert all(rank0["digests"][k] != rank0["digests_at_start"][k] for k in trained)
    assert rank0["stage"] == rank1["stage"] == 2
    losses = [json.loads((tmp_path / f"losses_rank{r}.json").read_text()) for r in (0, 1)]
    assert [s["stage"] for s in losses[0]] == [s["stage"] for s in losses[1]] == [1, 1, 2, 2]
    assert [s["loss"] for s in losses[0]] != [s["loss"] for s in losses[1]]  # other data, same weights

    # Evaluation: once, on rank zero, at the end of epoch 2, and logged with the training metrics.
    assert [p.name for p in (tmp_path / "eval").iterdir()] == ["epoch_0001"]
    report = json.loads((tmp_path / "eval" / "epoch_0001" / "eval.json").read_text())
    assert report["n_episodes"] == 1 and report["views_mode"] == "select"
    rows = metrics(tmp_path)
    logged = {k for row in rows for k, v in row.items() if v != ""}
    assert {"train/loss", "val/loss", "eval/success_rate", "train/view_usage/top", "train/stage"} <= logged
    ckpt = torch.load(tmp_path / "ck" / "last.ckpt", weights_only=False)
    assert int(ckpt["state_dict"]["stage"]) == 2 and ckpt["callbacks"]["SelectorStage"]["switched_at"] == 1
    assert ckpt["ChunkDataModule"]["train_epoch"] == 2


def test_ddp_two_processes_pretrain_the_mv_mae(bin40, tmp_path):
    callbacks = [
        {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
         "init_args": {"dirpath": str(tmp_path / "ck"), "save_last": True}},
        {"class_path": "rel_parts.RankProbe", "init_args": {"out": str(tmp_path)}},
    ]
    extra = (f"model:\n  init_args:\n    image_log_every_n_epochs: 1\n"
             f"    mae:\n      init_args: {{image_size: {CROP}}}\n")
    cfg = overlay(tmp_path, bin40, callbacks, extra)
    run_fit(tmp_path, [CONFIGS / "mae" / "box_in_bin.yaml", CONFIGS / "mae" / "cpu.yaml", cfg])
    rank0, rank1 = probes(tmp_path)
    assert rank0["digests"] == rank1["digests"] and rank0["digests"] != rank0["digests_at_start"]
    images = sorted(p.name for p in tmp_path.rglob("reconstruction_epoch*.png"))
    assert images == ["reconstruction_epoch0000.png", "reconstruction_epoch0001.png"]  # rank zero only
    assert any(row.get("val/loss") for row in metrics(tmp_path))
    assert (tmp_path / "ck" / "last.ckpt").is_file()
