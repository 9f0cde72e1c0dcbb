"""maeselect.compose: one view-choosing policy from one-camera Diffusion Policy checkpoints trained by
the CLI; each camera's copy acts exactly as the checkpoint it came from."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from maeselect.checkpoints import CheckpointError
from maeselect.compose import compose, save
from maeselect.contract import Observation
from maeselect.policy import CheckpointPolicy

ROOT = Path(__file__).resolve().parents[2]
SIZE = 72


@pytest.fixture(scope="module")
def one_camera_ckpts(tmp_path_factory) -> dict[str, Path]:
    """A Diffusion Policy per camera of box_in_bin (CPU overlay, 2 steps), trained by the CLI."""
    from maeselect.sim.collect import collect
    from maeselect.train import build_cli

    tmp = tmp_path_factory.mktemp("compose")
    collect("box_in_bin", tmp / "data", episodes=3, image_size=SIZE, seed=0, workers=1, progress=False)
    out = {}
    for cam in ("top", "left"):
        build_cli(
            [
                "fit",
                "--config", str(ROOT / "configs" / "box_in_bin_dp.yaml"),
                "--config", str(ROOT / "configs" / "cpu.yaml"),
                f"--data.init_args.data_dir={tmp / 'data'}",
                f"--model.init_args.views=[{cam}]",
                "--trainer.max_epochs=1",
                "--trainer.limit_train_batches=2",
                "--trainer.limit_val_batches=1",
                "--trainer.logger=false",
                f"--trainer.default_root_dir={tmp / cam}",
            ],
            run=True,
        )  # fmt: skip
        (out[cam],) = (tmp / cam).rglob("last.ckpt")
    return out


def _chunk(policy: CheckpointPolicy, camera: str, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    policy.reset(seed)
    qpos = np.linspace(-0.2, 0.2, 7)
    return policy.act(Observation({camera: frame}, qpos)).actions


def test_each_camera_of_the_composed_policy_acts_as_its_own_checkpoint(one_camera_ckpts, tmp_path):
    path = save(compose(one_camera_ckpts), tmp_path / "composed.ckpt")
    composed = CheckpointPolicy.from_checkpoint(path)
    assert composed.selecting and composed.cameras == ["top", "left"]
    assert composed.method == "resnet_per_view/diffusion_per_view/select"
    for cam, ckpt in one_camera_ckpts.items():
        alone = CheckpointPolicy.from_checkpoint(ckpt)
        np.testing.assert_allclose(_chunk(composed, cam), _chunk(alone, cam), atol=1e-6)
    # The two copies are different policies, and the fresh selector names a camera.
    assert not np.allclose(_chunk(composed, "top"), _chunk(composed, "left"))
    frame = np.zeros((SIZE, SIZE, 3), dtype=np.uint8)
    assert composed.act(Observation({"top": frame}, np.zeros(7))).next_views[0] in ("top", "left")
    assert torch.load(path, weights_only=False)["maeselect"]["composed_from"] == {
        c: str(p) for c, p in one_camera_ckpts.items()
    }


def test_compose_refuses_what_does_not_fit(one_camera_ckpts):
    top, left = one_camera_ckpts["top"], one_camera_ckpts["left"]
    with pytest.raises(CheckpointError, match=r"give one checkpoint for each \(missing \['left'\]"):
        compose({"top": top})
    with pytest.raises(CheckpointError, match=r"given for camera 'top' but sees \['left'\]"):
        compose({"top": left, "left": top})
    with pytest.raises(CheckpointError, match="does not exist"):
        compose({"top": top, "left": top.with_name("nothing.ckpt")})


def test_compose_select_script_writes_the_checkpoint_or_names_the_problem(one_camera_ckpts, tmp_path, capsys):
    from bench import compose_select

    top, left = one_camera_ckpts["top"], one_camera_ckpts["left"]
    out = tmp_path / "c.ckpt"
    assert compose_select.main(["--ckpt", f"top={top}", "--ckpt", f"left={left}", "--out", str(out)]) == 0
    assert CheckpointPolicy.from_checkpoint(out).selecting
    # A size file with a base gets its base's selector (bench/repro_cpu.yaml: hidden 64).
    sixteen = ["--size", str(ROOT / "bench" / "repro_cpu_16ep.yaml")]
    both = ["--ckpt", f"top={top}", "--ckpt", f"left={left}", "--out", str(out)]
    assert compose_select.main([*both, *sixteen]) == 0
    assert torch.load(out, weights_only=False)["hyper_parameters"]["selector"]["init_args"]["hidden"] == 64
    assert compose_select.main(["--ckpt", f"top={top}", "--out", str(tmp_path / "d.ckpt")]) == 2
    assert "missing ['left']" in capsys.readouterr().err and not (tmp_path / "d.ckpt").exists()
    with pytest.raises(SystemExit):
        compose_select.main(["--ckpt", str(top), "--out", str(out)])
    assert "give camera=path" in capsys.readouterr().err


def test_extract_gives_back_each_camera_policy_that_compose_put_in(one_camera_ckpts, tmp_path):
    """A per-camera policy's copy taken out as a one-camera policy acts as that copy did."""
    from maeselect.compose import extract

    joint = save(compose(one_camera_ckpts), tmp_path / "composed.ckpt")
    for cam, ckpt in one_camera_ckpts.items():
        alone = CheckpointPolicy.from_checkpoint(save(extract(joint, cam), tmp_path / f"{cam}.ckpt"))
        assert not alone.selecting and alone.views == [cam]
        np.testing.assert_allclose(
            _chunk(alone, cam), _chunk(CheckpointPolicy.from_checkpoint(ckpt), cam), atol=1e-6
        )
    assert torch.load(tmp_path / "top.ckpt", weights_only=False)["maeselect"]["extracted_from"] == {
        "top": str(joint)
    }
    with pytest.raises(CheckpointError, match="no per-camera copies"):
        extract(one_camera_ckpts["top"], "top")
    with pytest.raises(CheckpointError, match=r"camera 'wrist' is not among .* \['top', 'left'\]"):
        extract(joint, "wrist")
