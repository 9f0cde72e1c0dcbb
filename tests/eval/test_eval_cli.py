"""``python cli.py eval`` and the choice of checkpoints for ``--ckpt_dir --last N``."""

from __future__ import annotations

import json

import pytest
import torch

import cli
from maeselect.eval.cli import last_checkpoints


def test_eval_cli_runs_the_expert_and_resumes(tiny, tmp_path, capsys):
    out = tmp_path / "ev"
    argv = [
        "eval",
        "--expert",
        tiny,
        "--episodes",
        "4",
        "--seed",
        "100000",
        "--out",
        str(out),
        "--chunk-size",
        "20",
        "--no-progress",
        "--video",
    ]
    assert cli.main(argv) == 0
    report = json.loads((out / "eval.json").read_text())
    assert report["seeds"] == [100000, 100001, 100002, 100003]
    assert report["successes"] == 3  # 100003 % 4 == 3: the tiny expert's deliberate failure
    assert sorted(p.name for p in (out / "videos").iterdir()) == [f"seed_{s}.mp4" for s in report["seeds"]]
    printed = capsys.readouterr().out
    assert "success 3/4 = 75% [30, 95]" in printed and str(out / "eval.json") in printed
    assert cli.main(argv) == 0  # a rerun resumes: nothing left to do, same report
    again = json.loads((out / "eval.json").read_text())
    assert again["episodes"] == report["episodes"]


def test_eval_cli_bad_views_are_explained(tiny, tmp_path, capsys):
    rc = cli.main(
        [
            "eval",
            "--expert",
            tiny,
            "--episodes",
            "1",
            "--out",
            str(tmp_path),
            "--views",
            "wrist",
            "--no-progress",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "wrist" in err and "'front', 'side', 'top'" in err
    rc = cli.main(
        [
            "eval",
            "--expert",
            tiny,
            "--episodes",
            "1",
            "--out",
            str(tmp_path),
            "--views",
            "select",
            "--no-progress",
        ]
    )
    assert rc == 2 and "--views select needs a view-selecting policy" in capsys.readouterr().err


def test_missing_checkpoint_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["eval", "--ckpt_path", str(tmp_path / "nope.ckpt"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("last_epoch", "expected"),
    [
        (299, ["epoch=0099", "epoch=0199", "epoch=0299"]),  # last.ckpt duplicates epoch 299: ignored
        (349, ["epoch=0199", "epoch=0299", "last"]),  # last.ckpt is a later state: counts
    ],
)
def test_last_checkpoints_by_epoch(tmp_path, last_epoch, expected):
    for e in (99, 199, 299, 9):
        torch.save({"epoch": e, "global_step": e * 10}, tmp_path / f"epoch={e:04d}.ckpt")
    torch.save({"epoch": last_epoch, "global_step": last_epoch * 10}, tmp_path / "last.ckpt")
    got = [p.stem for p in last_checkpoints(tmp_path, 3)]
    assert got == expected


def test_last_checkpoints_refuses_ambiguous_folders(tmp_path):
    for run in ("a", "b"):
        (tmp_path / run / "checkpoints").mkdir(parents=True)
        torch.save({"epoch": 1}, tmp_path / run / "checkpoints" / "epoch=0001.ckpt")
    with pytest.raises(ValueError, match="several runs"):
        last_checkpoints(tmp_path, 3)
    assert [p.stem for p in last_checkpoints(tmp_path / "a", 3)] == ["epoch=0001"]


def test_best_of_the_last_checkpoints_is_reported(tiny, tmp_path, capsys):
    from eval_policies import BadActionPolicy

    from maeselect.eval import evaluate
    from maeselect.eval.cli import evaluate_checkpoints

    # Three "checkpoints" of different quality: the expert spoilt (NaN actions) on some seeds.
    spoilt = {"epoch=0099": {0, 1}, "epoch=0199": {0}, "epoch=0299": {1}}
    ckpts = [tmp_path / f"{stem}.ckpt" for stem in spoilt]

    def run_one(ckpt, sub):
        policy = BadActionPolicy(tiny, bad_seeds=spoilt[ckpt.stem], chunk_size=20)
        return evaluate(policy, tiny, range(4), sub, progress=False, checkpoint=str(ckpt))

    out = tmp_path / "out"
    best = evaluate_checkpoints(ckpts, out, run_one)
    on_disk = json.loads((out / "eval.json").read_text())
    assert on_disk == best
    # 1/4, 2/4, 2/4 (seed 3 always fails): the tie goes to the later checkpoint.
    assert [c["successes"] for c in best["selection"]["candidates"]] == [1, 2, 2]
    assert best["selection"]["best"] == "epoch=0299" and best["checkpoint"].endswith("epoch=0299.ckpt")
    assert (out / best["plot"]).is_file() and best["plot"] == "epoch=0299/views.png"
    assert all(
        (out / stem / "eval.json").is_file() and (out / stem / "views.png").is_file() for stem in spoilt
    )
    assert "best of 3: epoch=0299" in capsys.readouterr().out
