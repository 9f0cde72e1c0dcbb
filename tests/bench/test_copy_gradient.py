"""bench/copy_gradient.py on real (tiny) checkpoints: a per-camera MAE-Select and MAE-Diffusion on one
camera, trained by Lightning on real demonstrations."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests" / "policy"))

import copy_gradient  # noqa: E402
from policy_parts import bin_data_args, bin_module, collect_bin, fit_tiny  # noqa: E402


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    from maeselect.data import ChunkDataModule

    tmp = tmp_path_factory.mktemp("copygrad")
    data = bin_data_args(collect_bin(tmp / "data"))
    modules = {
        "joint": bin_module(
            objective="counterfactual",
            objective_args={"train_views": "all"},
            decoder_per_view=True,
            phi_per_view=True,
            chunk_t_views="all",
            lambda2=0.5,
            stage_two_at=0.0,
        ),
        "one": bin_module(selector=None, views=["left"]),
    }
    out = {name: fit_tiny(module, ChunkDataModule(**data), tmp / name) for name, module in modules.items()}
    config = out["joint"].parents[1] / "config.yaml"
    config.write_text(yaml.safe_dump({"data": {"init_args": data}, "trainer": {"gradient_clip_val": 1.0}}))
    return out


def test_copy_gradient_compares_each_term_and_part_against_its_expected_share(ckpts, tmp_path, monkeypatch):
    monkeypatch.setattr(copy_gradient, "RESULTS", tmp_path)
    args = ["--joint", str(ckpts["joint"]), "--one", str(ckpts["one"]), "--camera", "left"]
    assert copy_gradient.main([*args, "--batches", "1", "--draws", "4", "--name", "t"]) == 0
    report = json.loads((tmp_path / "copy_gradient_box_in_bin_t.json").read_text())
    assert report["joint_stage"] == 2 and report["draws"] == 4 and report["command"].endswith("--name t")
    (batch,) = report["per_batch"]
    # Each copy's action terms are means over the two cameras; lambda2 1/2 against 1: half of each.
    assert set(batch) == {"action", "next_action", "mae", "total"}
    for parts in batch.values():
        assert set(parts) <= {"encoder", "mae_decoder", "action_decoder"} and "encoder" in parts
        for p in parts.values():
            assert p["expected"] == 0.5
            assert p["ratio"] > 0 and math.isfinite(p["ratio"]) and -1 <= p["cosine"] <= 1
            assert p["snr"]["copy"] > 0 and p["snr"]["one"] > 0
    assert report["at"] == str(ckpts["one"])
    assert "mae_decoder" in batch["mae"] and "action_decoder" not in batch["mae"]  # L_MAE never acts
    assert 0 < report["clip"]["copy"] <= 1 and 0 < report["clip"]["one"] <= 1


def test_copy_gradient_refuses_a_one_camera_policy_of_another_camera(ckpts):
    args = ["--joint", str(ckpts["joint"]), "--one", str(ckpts["one"]), "--camera", "top"]
    with pytest.raises(SystemExit, match="--one must see it alone"):
        copy_gradient.main(args)


def test_parts_of_a_one_camera_policy():
    assert copy_gradient.part("decoder.denoiser.head.weight") == "action_decoder"
    assert copy_gradient.part("observation.mae.decoder_blocks.0.attn.qkv.weight") == "mae_decoder"
    assert copy_gradient.part("observation.mae.mask_token") == "mae_decoder"
    assert copy_gradient.part("observation.mae.blocks.0.attn.qkv.weight") == "encoder"


def test_copy_gradient_at_other_weights_needs_a_policy_of_that_camera_alone(ckpts):
    args = ["--joint", str(ckpts["joint"]), "--one", str(ckpts["one"]), "--camera", "left"]
    with pytest.raises(SystemExit, match="a policy of 'left' alone"):
        copy_gradient.main([*args, "--at", str(ckpts["joint"])])
