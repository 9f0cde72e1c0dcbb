"""The decoder memory's view, position and observed/estimated embedding (``memory_embedding``).

Both transformer decoders build their memory's context tokens in one place
(:mod:`maeselect.models.decoders.memory`). Without the embedding the memory is a set: permuting the
context tokens leaves the chunk unchanged, so a decoder cannot tell which camera's block a token
is in, nor which camera was observed. With it, marking the other camera as observed changes the
memory and the chunk.
"""

from __future__ import annotations

import pytest
import torch

from maeselect.models.decoders import ACTDecoder, DiffusionDecoder
from maeselect.models.decoders.memory import MemoryEmbedding, TokenLayout
from maeselect.models.decoders.per_view import PerViewDecoder

D, S, A, T, B = 16, 3, 2, 4, 2
GRID = 4  # tokens a view: a 2x2 patch grid
MAE_LAYOUT = TokenLayout(num_views=2, blocks=(0, 1), camera_ids=(0, 1))
"""An MV-MAE context: both views' blocks, the sample's camera observed and the other estimated."""


def tiny(kind: str, on: bool, layout: TokenLayout | None = MAE_LAYOUT):
    torch.manual_seed(0)
    if kind == "diffusion":
        dec = DiffusionDecoder(
            D, S, A, T, hidden_dim=16, layers=1, heads=2, dropout=0.0, num_inference_steps=2,
            memory_embedding=on,
        )
    else:
        dec = ACTDecoder(
            D, S, A, T, hidden_dim=16, heads=2, encoder_layers=1, memory_layers=1, layers=1, ffn_dim=32,
            dropout=0.0, memory_embedding=on,
        )
    if layout is not None:
        dec.set_token_layout(layout)
    return dec.eval()


def chunk(dec, context: torch.Tensor, qpos: torch.Tensor, view: torch.Tensor | None) -> torch.Tensor:
    return dec.sample(context, qpos, generator=torch.Generator().manual_seed(0), view=view)


def inputs(n: int = 2 * GRID):
    g = torch.Generator().manual_seed(1)
    return torch.randn(B, n, D, generator=g), torch.rand(B, S, generator=g) * 2 - 1


@pytest.mark.parametrize("kind", ["diffusion", "act"])
def test_the_option_gives_both_decoders_the_one_memory_embedding_and_off_keeps_their_weights(kind):
    on, off = tiny(kind, True), tiny(kind, False)
    assert type(on.memory_embed) is MemoryEmbedding and on.memory_embed.layout == MAE_LAYOUT
    assert off.memory_embed is None
    # Off, the weights are named as before the option existed: old checkpoints load as they were.
    assert set(on.state_dict()) - set(off.state_dict()) == {
        "memory_embed.view.weight", "memory_embed.observed.weight"
    }
    tiny(kind, False).load_state_dict(off.state_dict())
    with pytest.raises(ValueError, match="memory_embedding: true needs the context's token layout"):
        chunk(tiny(kind, True, layout=None), *inputs(), torch.zeros(B, dtype=torch.long))


@pytest.mark.parametrize("kind", ["diffusion", "act"])
def test_with_it_on_marking_the_other_camera_observed_changes_the_memory_and_the_chunk(kind):
    dec = tiny(kind, True)
    context, qpos = inputs()
    top, left = torch.zeros(B, dtype=torch.long), torch.ones(B, dtype=torch.long)
    emb = dec.memory_embed
    assert not torch.allclose(emb(context.shape[1], top, B, "cpu"), emb(context.shape[1], left, B, "cpu"))
    assert not torch.allclose(chunk(dec, context, qpos, top), chunk(dec, context, qpos, left), atol=1e-4)
    ids, observed = emb.token_views(context.shape[1], top, B, "cpu")
    assert ids[0].tolist() == [0] * GRID + [1] * GRID
    assert observed[0].tolist() == [True] * GRID + [False] * GRID


@pytest.mark.parametrize("kind", ["diffusion", "act"])
def test_without_it_the_memory_is_a_set_and_with_it_the_order_counts(kind):
    context, qpos = inputs()
    view = torch.zeros(B, dtype=torch.long)
    # Swap the two cameras' blocks and shuffle the tokens inside them.
    perm = torch.cat([torch.tensor([6, 4, 7, 5]), torch.tensor([1, 3, 0, 2])])
    off, on = tiny(kind, False), tiny(kind, True)
    same = chunk(off, context, qpos, view), chunk(off, context[:, perm], qpos, view)
    assert torch.allclose(*same, atol=1e-5)
    moved = chunk(on, context, qpos, view), chunk(on, context[:, perm], qpos, view)
    assert not torch.allclose(*moved, atol=1e-4)


def test_a_context_of_the_seen_view_only_takes_its_camera_from_the_sample():
    # ResNet or MV-MAE encoder tokens: one block, the sample's camera, always observed.
    emb = MemoryEmbedding(16, TokenLayout(num_views=3, blocks=None, camera_ids=(2, 0, 1)))
    ids, observed = emb.token_views(GRID, torch.tensor([0, 2]), 2, "cpu")
    assert ids.tolist() == [[2] * GRID, [1] * GRID] and observed.all()
    with pytest.raises(ValueError, match=r"needs each sample's camera \(view=\(B,\)\)"):
        emb.token_views(GRID, None, 2, "cpu")
    # A fixed two-camera baseline: its blocks and what it sees are fixed, no camera needed.
    fixed = MemoryEmbedding(16, TokenLayout(num_views=3, blocks=(2, 0), camera_ids=(2, 0, 1), seen=(2, 0)))
    ids, observed = fixed.token_views(2 * GRID, None, 1, "cpu")
    assert ids.tolist() == [[2] * GRID + [0] * GRID] and observed.all()
    with pytest.raises(ValueError, match="do not split into 2 equal view blocks"):
        fixed.token_views(7, None, 1, "cpu")
    with pytest.raises(ValueError, match=r"view ids must be in \[0, 2\)"):
        TokenLayout(num_views=2, blocks=(0, 2), camera_ids=(0, 1))


def test_every_head_of_a_per_camera_decoder_reads_the_layout_and_its_samples_camera():
    heads = [tiny("act", True, layout=None) for _ in range(2)]  # ACT samples without noise
    dec = PerViewDecoder(heads).eval()
    dec.set_token_layout(MAE_LAYOUT)
    assert all(h.memory_embed.layout == MAE_LAYOUT for h in heads)
    context, qpos = inputs()
    view = torch.tensor([0, 1])
    both = chunk(dec, context, qpos, view)
    assert torch.allclose(both[1:], chunk(heads[1], context[1:], qpos[1:], view[1:]), atol=1e-6)
