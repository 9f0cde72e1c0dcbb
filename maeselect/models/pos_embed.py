"""Fixed 2D sine-cosine position embeddings for a grid of patches (MV-MAE, paper Sec. 3.2).

For a token at row ``i`` and column ``j`` of an ``h x w`` grid and an embedding of ``dim`` channels
(``dim`` divisible by 4, ``q = dim / 4``, frequencies ``omega_k = 10000 ** (-k / q)``, k = 0..q-1):

- channels ``[0, q)``:       ``sin(i * omega_k)``   (rows)
- channels ``[q, 2q)``:      ``cos(i * omega_k)``   (rows)
- channels ``[2q, 3q)``:     ``sin(j * omega_k)``   (columns)
- channels ``[3q, 4q)``:     ``cos(j * omega_k)``   (columns)

Half the channels encode the row, half the column. Tokens are numbered row-major (``i * w + j``),
the order in which a feature map (C, h, w) is flattened into patches.
"""

from __future__ import annotations

import torch


def sincos_1d(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """Sine-cosine embedding of 1D ``positions`` (N,) into (N, dim): ``dim / 2`` sines then cosines."""
    if dim % 2:
        raise ValueError(f"a 1D sin-cos embedding needs an even dimension; got {dim}")
    half = dim // 2
    # float64 so that large positions keep their phase exactly before the final cast.
    omega = 1.0 / 10000.0 ** (torch.arange(half, dtype=torch.float64) / half)
    angles = positions.to(torch.float64)[:, None] * omega[None, :]
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=1)


def sincos_2d(dim: int, grid_h: int, grid_w: int | None = None) -> torch.Tensor:
    """Fixed 2D sin-cos embedding of an ``grid_h x grid_w`` patch grid: (grid_h * grid_w, dim) float32.

    Raises ``ValueError`` when ``dim`` is not divisible by 4 (each axis needs sines and cosines).
    """
    grid_w = grid_h if grid_w is None else grid_w
    if dim % 4:
        raise ValueError(f"a 2D sin-cos position embedding needs a dimension divisible by 4; got {dim}")
    if grid_h < 1 or grid_w < 1:
        raise ValueError(f"patch grid must be at least 1x1; got {grid_h}x{grid_w}")
    rows = torch.arange(grid_h).repeat_interleave(grid_w)
    cols = torch.arange(grid_w).repeat(grid_h)
    return torch.cat([sincos_1d(rows, dim // 2), sincos_1d(cols, dim // 2)], dim=1).float()
