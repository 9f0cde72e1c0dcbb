"""bench/view_visibility.py on real expert episodes and real MuJoCo segmentation renders."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench import view_visibility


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


def test_a_divider_leaves_each_camera_half_the_episodes(tmp_path):
    """On peek_bin one held-out episode hides the bin on the left, the next on the right (seeds
    900000, 900001): each camera sees it in one of the two, the camera chosen per episode in both.
    A count that ignored occlusion, or pooled the cameras, would see it in both from either."""
    out = tmp_path / "v.json"
    args = ["--tasks", "peek_bin", "--cameras", "left30,right30", "--episodes", "2", "--size", "32"]
    assert view_visibility.main([*args, "--out", str(out)]) == 0
    r = json.loads(out.read_text())["tasks"]["peek_bin"]
    for phase in ("start", "lifted"):
        room = r["phases"][phase]["headroom"]["container"]
        assert room["episodes"] == 2 and room["episodes_seen"] == {"left30": 0.5, "right30": 0.5}, room
        assert room["best_fixed"] <= 0.55 and room["per_episode_best"] >= 0.9, room
    # The box, in front of the divider, both cameras see before the grasp.
    assert min(r["phases"]["start"]["headroom"]["box"]["fixed"].values()) >= 0.8


@pytest.mark.slow
def test_the_suite_gets_a_file_per_task(tmp_path):
    args = ["--tasks", "suite", "--episodes", "2", "--size", "32", "--out", str(tmp_path)]
    assert view_visibility.main(args) == 0
    for task in ("peek_pick", "peek_bin", "peek_two_bins"):
        r = json.loads((tmp_path / f"view_visibility_{task}.json").read_text())["tasks"][task]
        assert (tmp_path / f"view_visibility_{task}.png").stat().st_size > 0
        phase, body = ("reached", "box") if task == "peek_pick" else ("lifted", "container")
        room = r["phases"][phase]["headroom"][body]
        assert set(room["episodes_seen"].values()) == {0.5} and room["per_episode_best"] >= 0.9, room


def test_headroom_from_counts():
    """Two episodes, two cameras: `a` sees the body in all of episode 0 and none of episode 1, `b` in
    half of each. Fixed, each sees it in half the steps of an episode on average; chosen per episode,
    in 0.75 (all of episode 0 from `a`, half of episode 1 from `b`)."""
    def ep(steps, a, b):
        return {"p": {"steps": steps, "seen": {"a": np.array([a]), "b": np.array([b])},
                      "area": {"a": np.array([a]), "b": np.array([b])}}}

    table = view_visibility.summarize([ep(10, 10, 5), ep(20, 0, 10)], ["p"], ["a", "b"], ["box"], 8)
    room = table["p"]["headroom"]["box"]
    assert room["fixed"] == {"a": 0.5, "b": 0.5} and room["per_episode_best"] == 0.75
    assert room["episodes_seen"] == {"a": 0.5, "b": 1.0}
    assert table["p"]["steps"] == 30 and table["p"]["a"]["box_visible"] == round(10 / 30, 4)
