"""Faults and bad input (issue 8, item 4), each failing clearly or recovering; real processes, files
and checkpoints.

Covered elsewhere, not repeated here:

- a collect worker SIGKILLed mid-episode, then the same command again -> the folder is byte-identical
  to an uninterrupted run, no corrupt or duplicated episode: tests/sim/test_collect.py::
  test_sigkill_of_a_worker_fails_cleanly_then_rerun (and ::test_sigkill_of_the_collector_then_rerun);
- collect into an unwritable folder: tests/sim/test_collect.py::test_unwritable_output_folder;
- a config typo on the command line: tests/test_configs.py::test_config_typo_names_the_key;
- foreign / stats-less checkpoint *dicts*: tests/policy/test_training.py::
  test_policy_refuses_foreign_checkpoints;
- an evaluation interrupted by an exception, a cut jsonl line, a rerun with other settings:
  tests/eval/test_eval_rollout.py::test_interrupted_evaluation_resumes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import lightning as L
import pytest
import torch
from rel_parts import CROP, FRAME, StepLosses, datamodule, tiny_policy_module, trainer

import cli
from maeselect.checkpoints import CheckpointError
from maeselect.train import OutputDirError, build_cli

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
SIM_TESTS = ROOT / "tests" / "sim"
pytestmark = pytest.mark.filterwarnings("ignore:LightningCLI.s args parameter")


def no_times(episodes: list[dict]) -> list[dict]:
    return [{k: v for k, v in e.items() if k not in ("wall_time_s", "timing")} for e in episodes]


def jsonl_records(path: Path) -> list[dict]:
    """The complete episode records of an episodes.jsonl (a line cut by a kill is not one)."""
    out = []
    for line in path.read_text().splitlines()[1:]:
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out


# -- evaluation --------------------------------------------------------------------------------------
def test_evaluation_sigkilled_mid_run_keeps_its_episodes_and_a_rerun_resumes(tiny, tmp_path):
    args = ["eval", "--expert", tiny, "--episodes", "10", "--chunk-size", "20", "--video", "--no-progress"]
    assert cli.main([*args, "--out", str(tmp_path / "reference")]) == 0
    reference = json.loads((tmp_path / "reference" / "eval.json").read_text())

    out = tmp_path / "killed"
    code = (f"import sys; sys.path.insert(0, {str(SIM_TESTS)!r}); sys.path.insert(0, {str(ROOT)!r})\n"
            "from maeselect.sim import registry\n"
            "registry.TASKS['tiny'] = 'tiny_task:TinyTask'\n"
            "import cli\n"
            "sys.exit(cli.main(sys.argv[1:]))\n")
    proc = subprocess.Popen([sys.executable, "-c", code, *args, "--out", str(out)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    jsonl = out / "episodes.jsonl"
    t0 = time.monotonic()
    while not (jsonl.is_file() and len(jsonl_records(jsonl)) >= 3):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 120, "no episode finished in time"
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    kept = jsonl_records(jsonl)
    assert 3 <= len(kept) < 10, "the evaluation was not interrupted mid-way"
    assert [e["seed"] for e in kept] == reference["seeds"][: len(kept)]
    kept_lines = jsonl.read_text().splitlines()[: 1 + len(kept)]

    assert cli.main([*args, "--out", str(out)]) == 0  # the same command again
    resumed = json.loads((out / "eval.json").read_text())
    assert resumed["complete"] and resumed["n_episodes"] == 10
    assert no_times(resumed["episodes"]) == no_times(reference["episodes"])
    records = jsonl_records(jsonl)
    assert sorted(e["seed"] for e in records) == reference["seeds"]  # each episode once: none redone
    assert jsonl.read_text().splitlines()[: 1 + len(kept)] == kept_lines  # finished ones untouched
    videos = sorted(p.name for p in (out / "videos").iterdir())
    assert videos == [f"seed_{s}.mp4" for s in reference["seeds"]]  # no half-written temporary left
    assert not [p for p in out.rglob(".*")]


def test_evaluation_into_an_unwritable_folder_fails_before_any_episode(tiny, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    rc = cli.main(["eval", "--expert", tiny, "--episodes", "1", "--out", str(blocker / "ev"),
                   "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and f"output folder {blocker / 'ev'} is not writable" in err and "Traceback" not in err


# -- checkpoints -----------------------------------------------------------------------------------
def edited_checkpoint(src: Path, dst: Path, edit) -> Path:
    ckpt = torch.load(src, weights_only=False)
    edit(ckpt)
    torch.save(ckpt, dst)
    return dst


def test_eval_refuses_a_checkpoint_of_another_task_or_camera_set(policy_ckpt, tmp_path, capsys):
    def run(*extra: str) -> str:
        rc = cli.main(["eval", "--ckpt_path", str(ckpt), "--episodes", "1", "--out", str(tmp_path / "ev"),
                       "--no-progress", *extra])
        err = capsys.readouterr().err
        assert rc == 2 and "Traceback" not in err, err
        return err

    ckpt = policy_ckpt
    assert "was trained on task 'box_in_bin'; it cannot be evaluated on 'box_in_cabinet'" in run(
        "--task", "box_in_cabinet")
    valid = "valid --views: ['select', 'top', 'left']"
    assert f"--views: camera(s) ['front'] unknown to the policy; {valid}" in run("--views", "front")

    def real_robot(ckpt):  # a policy of a real rig: no task, cameras the simulator does not have
        ckpt["hyper_parameters"].update(task=None, cameras=["cam_high", "cam_low"])
        ckpt["maeselect"]["spec"].update(task=None, cameras=["cam_high", "cam_low"])

    ckpt = edited_checkpoint(policy_ckpt, tmp_path / "rig.ckpt", real_robot)
    assert "names no task; pass --task" in run()
    assert "the policy's cameras ['cam_high', 'cam_low'] are not cameras of task 'box_in_bin'" in run(
        "--task", "box_in_bin")
    assert not (tmp_path / "ev" / "episodes.jsonl").exists()


def test_checkpoint_without_normalisation_statistics_is_refused(policy_ckpt, bin40, tmp_path, capsys):
    def drop_stats(ckpt):
        ckpt["state_dict"]["normalizer.fitted"] = torch.tensor(False)

    ckpt = edited_checkpoint(policy_ckpt, tmp_path / "nostats.ckpt", drop_stats)
    rc = cli.main(["eval", "--ckpt_path", str(ckpt), "--episodes", "1", "--out", str(tmp_path / "ev"),
                   "--no-progress"])
    assert rc == 2 and "carries no normalisation statistics" in capsys.readouterr().err
    steps = StepLosses(str(tmp_path))
    with pytest.raises(CheckpointError, match=f"checkpoint {ckpt} carries no normalisation statistics"):
        trainer(tmp_path, 2, [steps]).fit(tiny_policy_module(), datamodule(bin40), ckpt_path=ckpt,
                                          weights_only=False)
    assert steps.steps == []  # refused before any training step


@pytest.mark.parametrize(
    ("change", "module_kw", "data_kw", "message"),
    [
        ("decoder", {"decoder": "act"}, {}, "decoder: checkpoint 'DiffusionDecoder', this run 'ACTDecoder'"),
        # The view order is the meaning of the view embeddings: the same cameras swapped are another policy.
        ("cameras", {"cameras": ["left", "top"]}, {"cameras": ["left", "top"]},
         "cameras: checkpoint ['top', 'left'], this run ['left', 'top']"),
        ("task", {"task": "box_in_cabinet"}, {"task": None},
         "task: checkpoint 'box_in_bin', this run 'box_in_cabinet'"),
        ("selector", {"select": False, "views": ["top"]}, {},
         "selector: checkpoint 'ViewSelector', this run None"),
        ("chunk", {"chunk_size": 10}, {"chunk_size": 10}, "chunk_size: checkpoint 20, this run 10"),
    ],
)
def test_resuming_into_another_configuration_is_refused(change, module_kw, data_kw, message, policy_ckpt,
                                                        bin40, tmp_path):
    steps = StepLosses(str(tmp_path))
    with pytest.raises(CheckpointError) as e:
        trainer(tmp_path, 2, [steps]).fit(tiny_policy_module(**module_kw), datamodule(bin40, **data_kw),
                                          ckpt_path=policy_ckpt, weights_only=False)
    assert message in str(e.value) and str(policy_ckpt) in str(e.value)
    assert steps.steps == []


# -- training output and data folders ---------------------------------------------------------------
def fit_cli(tmp_path: Path, data_dir: Path, overlay: str, *args: str) -> StepLosses:
    cfg = tmp_path / "overlay.yaml"
    cfg.write_text(f"""
trainer:
  max_epochs: 1
  limit_train_batches: 1
  limit_val_batches: 0
  enable_progress_bar: false
data:
  init_args: {{data_dir: {data_dir}, image_size: {FRAME}, crop_size: {CROP}, batch_size: 8}}
{overlay}""")
    argv = ["fit", "--config", str(CONFIGS / "box_in_bin_mae_select.yaml"),
            "--config", str(CONFIGS / "cpu.yaml"), "--config", str(cfg), "--trainer.logger=false", *args]
    return build_cli(argv)


@pytest.mark.parametrize("where", ["default_root_dir", "checkpoint", "eval", "logger"])
def test_training_into_an_unwritable_folder_fails_before_any_step(where, bin40, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    bad = blocker / "run"
    steps = {"class_path": "rel_parts.StepLosses", "init_args": {"out": str(tmp_path / "steps")}}
    callbacks = {
        "default_root_dir": [steps],
        "checkpoint": [steps, {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                               "init_args": {"dirpath": str(bad)}}],
        "eval": [steps, {"class_path": "maeselect.eval.callback.EvalCallback",
                         "init_args": {"out_dir": str(bad)}}],
        "logger": [steps],
    }[where]
    overlay = "trainer:\n  callbacks:\n" + "".join(f"  - {json.dumps(cb)}\n" for cb in callbacks)
    args = {"default_root_dir": [f"--trainer.default_root_dir={bad}"],
            "logger": ["--trainer.logger=lightning.pytorch.loggers.CSVLogger",
                       f"--trainer.logger.save_dir={bad}"],
            }.get(where, [f"--trainer.default_root_dir={tmp_path / 'ok'}"])
    what = {"default_root_dir": "trainer.default_root_dir", "checkpoint": "ModelCheckpoint dirpath",
            "eval": "EvalCallback out_dir", "logger": "CSVLogger save_dir"}[where]
    with pytest.raises(OutputDirError, match=f"{what} {bad} is not a writable folder"):
        fit_cli(tmp_path, bin40, overlay, *args)
    assert not (tmp_path / "steps").exists()  # StepLosses writes its file at the end of any fit


def test_generating_data_into_an_unwritable_folder_fails_clearly(tmp_path):
    from maeselect.sim.collect import CollectError

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    dm = datamodule(blocker / "data", episodes=1)
    with pytest.raises(CollectError, match=f"output folder {blocker / 'data'} is not writable"):
        dm.prepare_data()


# -- configuration ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("yaml_text", "key"),
    [
        ("data:\n  init_args:\n    batchsize: 8\n", "batchsize"),
        ("model:\n  init_args:\n    decoder:\n      init_args:\n        hiden_dim: 8\n", "hiden_dim"),
        ("trainer:\n  max_epoch: 3\n", "max_epoch"),
        ("trainer:\n  callbacks:\n  - class_path: maeselect.eval.callback.EvalCallback\n"
         "    init_args: {every_n_epoch: 3}\n", "every_n_epoch"),
    ],
    ids=["data", "decoder", "trainer", "callback"],
)
def test_a_typo_in_a_config_file_names_the_key(yaml_text, key, tmp_path, capsys):
    typo = tmp_path / "typo.yaml"
    typo.write_text(yaml_text)
    with pytest.raises(SystemExit) as e:
        build_cli(["--config", str(CONFIGS / "box_in_bin_mae_select.yaml"), "--config", str(typo)], run=False)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"'{key}'" in err and ("is not accepted" in err or "does not accept" in err)


def test_an_mv_mae_checkpoint_of_other_cameras_or_sizes_is_refused(bin40, policy_ckpt, tmp_path, capsys):
    """The joint stage's ``mae_ckpt`` (a real pretraining checkpoint) must match the policy's cameras and
    image size; a policy checkpoint is not one, and an MV-MAE checkpoint is no policy for ``eval``."""
    from lightning.pytorch.callbacks import ModelCheckpoint
    from rel_parts import TINY_MAE

    from maeselect.models.mvmae import MVMAE
    from maeselect.pretrain import MAEPretrainModule

    L.seed_everything(0)
    mae = MAEPretrainModule(MVMAE(num_views=2, image_size=CROP, state_dim=7, **TINY_MAE),
                            cameras=["top", "left"], image_log_every_n_epochs=0)
    trainer(tmp_path, 1, [ModelCheckpoint(dirpath=tmp_path / "mae", save_last=True)],
            limit_train_batches=1).fit(mae, datamodule(bin40, pairs=False))
    mae_ckpt = str(tmp_path / "mae" / "last.ckpt")

    with pytest.raises(ValueError, match=r"pretrained on cameras \['top', 'left'\]; the policy's cameras "
                                         r"\['wrist'\] are not among them"):
        tiny_policy_module(mae_ckpt=mae_ckpt, mvmae=None, cameras=["top", "wrist"])
    with pytest.raises(ValueError, match=f"expects {CROP}px images; the policy sees 24px"):
        tiny_policy_module(mae_ckpt=mae_ckpt, mvmae=None, image_size=24)
    with pytest.raises(ValueError, match="is not an MV-MAE pretraining checkpoint"):
        tiny_policy_module(mae_ckpt=str(policy_ckpt), mvmae=None)
    assert tiny_policy_module(mae_ckpt=mae_ckpt, mvmae=None).cameras == ["top", "left"]  # the matching case

    rc = cli.main(["eval", "--ckpt_path", mae_ckpt, "--out", str(tmp_path / "ev"), "--no-progress"])
    assert rc == 2 and "is not a policy checkpoint" in capsys.readouterr().err


def test_fit_reports_bad_input_in_one_line(tmp_path):
    """`cli.py fit` prints maeselect's bad-input errors as one line naming the problem, no traceback."""
    root = Path(__file__).resolve().parents[2]
    rc = subprocess.run(
        [sys.executable, str(root / "cli.py"), "fit", "--config",
         str(root / "configs" / "box_in_bin_dp.yaml"), "--config", str(root / "configs" / "cpu.yaml"),
         f"--data.init_args.data_dir={tmp_path / 'none'}",
         "--data.init_args.task=null", "--trainer.fast_dev_run=true", "--trainer.logger=false"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )
    assert rc.returncode == 1, rc.stderr[-2000:]
    assert "fit: error:" in rc.stderr and "does not exist (data.init_args.data_dir)" in rc.stderr
    assert "python cli.py collect --task TASK" in rc.stderr  # and names the command that fills it
    assert "Traceback" not in rc.stderr
