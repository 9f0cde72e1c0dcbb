"""bench/image_reliance.py on a real (tiny) trained checkpoint and real collected demonstrations."""

from __future__ import annotations

import functools
import json
import shutil

import lightning as L
import pytest

from bench import image_reliance

SIZE = 32
# what the data module links into the model (lightning's CLI does it from the config)
LINKED = dict(cameras=["top", "left"], chunk_size=20, image_size=SIZE, task="box_in_bin")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from maeselect.data import ChunkDataModule
    from maeselect.models.decoders.diffusion import DiffusionDecoder
    from maeselect.policy_module import PolicyModule
    from maeselect.sim.collect import collect

    tmp = tmp_path_factory.mktemp("reliance")
    data = tmp / "data"
    collect("box_in_bin", data, episodes=3, cameras=["top", "left"], image_size=SIZE, seed=0, progress=False)
    dm = ChunkDataModule(str(data), batch_size=8, num_workers=0, val_fraction=0.34, **LINKED)
    module = PolicyModule(
        decoder=functools.partial(DiffusionDecoder, hidden_dim=32, layers=1, heads=2, num_inference_steps=3),
        observation="resnet",
        resnet={"out_dim": 32, "spatial": "tokens", "stages": 2},
        views=["top"],
        frame_size=SIZE,
        state_dim=7,
        action_dim=7,
        **LINKED,
    )
    L.seed_everything(0)
    t = L.Trainer(max_epochs=1, limit_train_batches=2, limit_val_batches=1, logger=False,
                  enable_progress_bar=False, enable_model_summary=False, default_root_dir=tmp)  # fmt: skip
    t.fit(module, dm)
    ckpt = tmp / "policy.ckpt"
    t.save_checkpoint(ckpt)
    return ckpt, data


def test_own_and_other_frames_are_compared_per_step(trained, tmp_path):
    ckpt, data = trained
    out = tmp_path / "r.json"
    assert (
        image_reliance.main(["--ckpt", str(ckpt), "--data", str(data), "--steps", "0,40", "--out", str(out)])
        == 0
    )
    report = json.loads(out.read_text())
    assert (
        report["views"] == ["top"]
        and report["chunk_size"] == 20
        and [r["t"] for r in report["steps"]] == [0, 40]
    )
    for r in report["steps"]:
        assert r["own_frames"] > 0 and r["mean_chunk"] >= 0
        assert r["ratio"] == pytest.approx(r["other_frames"] / r["own_frames"], rel=1e-2)
    # Any conv trunk reads its image: another episode's frames change the chunk somewhere.
    assert any(r["other_frames"] != r["own_frames"] for r in report["steps"])


def test_frames_of_another_size_are_fitted_to_the_policy(trained, tmp_path):
    from maeselect.sim.collect import collect

    ckpt, _ = trained
    big = tmp_path / "big"  # a robot's own recordings rarely come at the policy's frame size
    collect("box_in_bin", big, episodes=2, cameras=["top"], image_size=48, seed=5, progress=False)
    out = tmp_path / "r.json"
    assert (
        image_reliance.main(["--ckpt", str(ckpt), "--data", str(big), "--steps", "0", "--out", str(out)]) == 0
    )
    assert json.loads(out.read_text())["steps"][0]["own_frames"] > 0


def test_bad_input_names_what_is_wrong(trained, tmp_path):
    ckpt, data = trained
    with pytest.raises(SystemExit, match="not among the policy's cameras"):
        image_reliance.main(["--ckpt", str(ckpt), "--data", str(data), "--views", "wrist"])
    with pytest.raises(SystemExit, match="past the end"):
        image_reliance.main(["--ckpt", str(ckpt), "--data", str(data), "--steps", "990"])
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(sorted(data.glob("*.hdf5"))[0], one)
    with pytest.raises(SystemExit, match="needs 2 or more"):
        image_reliance.main(["--ckpt", str(ckpt), "--data", str(one)])
