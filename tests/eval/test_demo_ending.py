"""``make demo`` ends on what it made and where: its last lines name the video of the most
successful episode (the committed policy's when it solved one) and views.png, after the
reconstructions, the reports and the checkpoint, all existing. Real evaluations (tiny MuJoCo task,
view-selecting policy, video on) feed scripts/demo.py's ending."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

from eval_policies import RuleSelectPolicy

from maeselect.eval import evaluate

ROOT = Path(__file__).resolve().parents[2]


def load_demo():
    spec = importlib.util.spec_from_file_location("demo", ROOT / "scripts" / "demo.py")
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    return demo


def _made(out):
    ckpt = out / "runs" / "maeselect" / "abc" / "checkpoints" / "last.ckpt"
    recon = out / "runs" / "maeselect" / "xyz" / "images" / "reconstruction_epoch0011.png"
    for made in (ckpt, recon):  # stand-ins for what training leaves: only their paths are read
        made.parent.mkdir(parents=True)
        made.write_bytes(b"")
    return ckpt


def _paths(lines: list[str]) -> list[str]:
    return [
        m for line in lines for m in re.findall(r"(demo_(?:out|policy)/\S+?\.(?:mp4|png|json|ckpt))", line)
    ]


def test_demo_ends_with_the_paths_of_what_it_made(tiny, tmp_path, monkeypatch):
    demo = load_demo()
    out = tmp_path / "demo_out"
    monkeypatch.setattr(demo, "ROOT", tmp_path)
    monkeypatch.setattr(demo, "OUT", out)
    # Seeds 0-3: the tiny expert fails on seed 3, so the video shown must be of a solved episode.
    report = evaluate(RuleSelectPolicy(tiny, chunk_size=20), tiny, [3, 0, 1], out / "eval", video=True,
                      progress=False)  # fmt: skip
    ckpt = _made(out)
    lines = demo.ending(report, ckpt)
    text = "\n".join(lines)
    assert f"{report['successes']}/3 episodes solved" in text and "cameras chosen" in text
    for p in _paths(lines):
        assert (tmp_path / p).is_file(), p
    assert lines[-3] == "open these:"
    video, picture = _paths(lines[-2:])
    solved = {f"seed_{e['seed']}.mp4" for e in report["episodes"] if e["success"]}
    assert Path(video).name in solved and "(solved)" in lines[-2]
    assert picture == "demo_out/eval/views.png"


def test_the_committed_policys_solved_episode_is_the_one_to_open(tiny, tmp_path, monkeypatch):
    demo = load_demo()
    out = tmp_path / "demo_out"
    monkeypatch.setattr(demo, "ROOT", tmp_path)
    monkeypatch.setattr(demo, "OUT", out)
    monkeypatch.setattr(demo, "COMMITTED", tmp_path / "demo_policy" / "dp_select_box_in_cabinet.ckpt")
    # The freshly trained policy fails everything (seed 3: the tiny expert stops short); the
    # committed one solves some.
    fresh = evaluate(RuleSelectPolicy(tiny, chunk_size=20), tiny, [3], out / "eval", video=True,
                     progress=False)  # fmt: skip
    committed = evaluate(RuleSelectPolicy(tiny, chunk_size=20), tiny, [3, 0], out / demo.COMMITTED_EVAL,
                         video=True, progress=False)  # fmt: skip
    assert fresh["successes"] == 0 and committed["successes"] == 1
    lines = demo.ending(fresh, _made(out), committed)
    text = "\n".join(lines)
    assert "0/1 episodes solved" in text and "The committed DP-Select (demo_policy/" in text
    assert "1/2 episodes solved" in text
    video, picture = _paths(lines[-2:])
    assert video == f"demo_out/{demo.COMMITTED_EVAL}/videos/seed_0.mp4" and "(solved)" in lines[-2]
    assert picture == f"demo_out/{demo.COMMITTED_EVAL}/views.png"
    for p in (video, picture):
        assert (tmp_path / p).is_file(), p
