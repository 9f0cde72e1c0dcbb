"""bench/view_visibility.py on real expert episodes and real MuJoCo segmentation renders."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import view_visibility  # noqa: E402


def test_each_camera_sees_what_the_scene_hides_from_it(tmp_path):
    """Placed in the bin, the box is hidden from `left` by the bin's wall and still seen from
    straight above; before that both cameras see it. A count of every geom, or of the wrong body,
    would see the box from `left` in the bin too."""
    out = tmp_path / "vis.json"
    assert view_visibility.main(["--tasks", "box_in_bin", "--episodes", "1", "--out", str(out)]) == 0
    r = json.loads(out.read_text())["tasks"]["box_in_bin"]
    assert r["cameras"] == ["top", "left", "wrist"] and r["bodies"] == ["box", "container"]
    phases = r["phases"]
    assert list(phases) == ["start", "reached", "grasped", "lifted", "placed"]
    assert sum(p["steps"] for p in phases.values()) == 300  # every step of the episode, once
    assert phases["placed"]["left"]["box_visible"] == 0.0
    assert phases["placed"]["top"]["box_visible"] == 1.0
    for p in ("reached", "lifted"):
        assert phases[p]["left"]["box_visible"] == 1.0 and phases[p]["top"]["box_visible"] == 1.0
        # From the side the box shows larger than from 0.8 m straight above.
        assert phases[p]["left"]["box_pixels"] > phases[p]["top"]["box_pixels"] > 0
    assert out.with_suffix(".png").stat().st_size > 0


def test_an_unknown_body_names_the_scene_bodies(tmp_path):
    with pytest.raises(SystemExit, match="not in the scene of 'box_in_bin'.*'container'"):
        view_visibility.main(["--tasks", "box_in_bin", "--bodies", "box,bin", "--episodes", "1",
                              "--out", str(tmp_path / "v.json")])
