"""``make demo`` ends on what it made and where: its last lines name the video of the most
successful episode, views.png, the reconstructions, the report and the checkpoint, all existing.
A real evaluation (tiny MuJoCo task, view-selecting policy, video on) feeds scripts/demo.py's ending."""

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


def test_demo_ends_with_the_paths_of_what_it_made(tiny, tmp_path, monkeypatch):
    demo = load_demo()
    out = tmp_path / "demo_out"
    monkeypatch.setattr(demo, "ROOT", tmp_path)
    monkeypatch.setattr(demo, "OUT", out)
    # Seeds 0-3: the tiny expert fails on seed 3, so the video shown must be of a solved episode.
    report = evaluate(RuleSelectPolicy(tiny, chunk_size=20), tiny, [3, 0, 1], out / "eval", video=True,
                      progress=False)  # fmt: skip
    ckpt = out / "runs" / "maeselect" / "abc" / "checkpoints" / "last.ckpt"
    recon = out / "runs" / "maeselect" / "xyz" / "images" / "reconstruction_epoch0011.png"
    for made in (ckpt, recon):  # stand-ins for what training leaves: only their paths are read
        made.parent.mkdir(parents=True)
        made.write_bytes(b"")
    lines = demo.ending(report, ckpt)
    text = "\n".join(lines)
    assert f"{report['successes']}/3 episodes solved" in text
    listed = lines[lines.index("what the demo made:") + 1 :]
    paths = [m for line in listed for m in re.findall(r"(demo_out/\S+\.(?:mp4|png|json|ckpt))", line)]
    assert len(paths) == 5, listed  # video, views.png, reconstruction, eval.json, checkpoint
    for p in paths:
        assert (tmp_path / p).is_file(), p
    video = next(p for p in paths if p.endswith(".mp4"))
    solved = {f"seed_{e['seed']}.mp4" for e in report["episodes"] if e["success"]}
    assert Path(video).name in solved and "(solved)" in text
    assert lines[-1].endswith(str(ckpt.relative_to(tmp_path)))
