"""``memory_embedding: true`` from a config: the Lightning CLI parses it, the policy module hands the
decoder its context's layout, and one real training step (and its validation) runs on collected
box_in_bin demonstrations."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"


@pytest.fixture(scope="module")
def bin72(tmp_path_factory):
    from maeselect.sim.collect import collect

    out = tmp_path_factory.mktemp("bin72")
    collect("box_in_bin", out, episodes=2, image_size=72, seed=0, workers=1, progress=False)
    return out


ACT = ["--config", str(CONFIGS / "decoders" / "act.yaml")]


@pytest.mark.parametrize("decoder", [[], ACT], ids=["diffusion", "act"])
def test_a_config_with_the_memory_embedding_fits_one_step(decoder, bin72, tmp_path, monkeypatch):
    from maeselect.models.decoders.memory import MemoryEmbedding
    from maeselect.train import build_cli

    monkeypatch.chdir(tmp_path)
    c = build_cli(
        [
            "fit",
            "--config", str(CONFIGS / "box_in_bin_mae_select.yaml"),
            *decoder,
            "--config", str(CONFIGS / "cpu.yaml"),
            "--model.init_args.decoder.init_args.memory_embedding=true",
            "--trainer.fast_dev_run=true",
            "--trainer.logger=false",
            f"--data.init_args.data_dir={bin72}",
            "--data.init_args.episodes=2",
        ],
        run=True,
    )
    assert c.trainer.state.finished
    embed = c.model.decoder.memory_embed
    # The MV-MAE context: both cameras' blocks (its view ids), the sample's camera marked observed.
    assert isinstance(embed, MemoryEmbedding) and embed.layout.blocks == (0, 1)
    assert embed.layout.camera_ids == tuple(c.model.observation.mae_ids.tolist())
    # It trained in that step: the optimiser stepped it (AdamW keeps state only for a stepped tensor).
    assert c.trainer.optimizers[0].state[embed.view.weight]
