"""The chosen view against time over all episodes (the paper's Figures 4-5 as one picture).

Top panel: at every control step, the fraction of the episodes still running whose policy was
looking through each camera. Bottom panel: one row per episode (seed and outcome on the left),
coloured by the camera set given to the policy at each step, white after an episode ended early.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from maeselect.eval.report import view_label


def views_per_step(record: dict) -> list[list[str]]:
    """The camera set given to the policy at each executed step of an episode record."""
    starts = list(record["chunk_starts"]) + [record["steps"]]
    out: list[list[str]] = []
    for (a, b), views in zip(zip(starts[:-1], starts[1:], strict=True), record["views"], strict=True):
        out.extend([list(views)] * max(0, b - a))
    return out[: record["steps"]]


def plot_views(
    records: Sequence[dict], cameras: Sequence[str], path: str | Path, episode_len: int, title: str = ""
) -> Path:
    """Draw the chosen views of ``records`` (eval.json episode entries) to the PNG ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    per_step = [views_per_step(r) for r in records]
    labels = list(dict.fromkeys(view_label(v) for steps in per_step for v in steps))
    # Single cameras first in the policy's order, then combined sets.
    labels.sort(key=lambda s: (s not in cameras, cameras.index(s) if s in cameras else 0, s))
    index = {lab: i for i, lab in enumerate(labels)}
    raster = np.full((len(records), episode_len), -1, dtype=int)
    for row, steps in enumerate(per_step):
        for t, views in enumerate(steps[:episode_len]):
            raster[row, t] = index[view_label(views)]

    colors = plt.get_cmap("tab10").colors
    n = len(records)
    fig, (ax_frac, ax_ep) = plt.subplots(
        2,
        1,
        figsize=(9, 2.6 + min(10.0, 0.16 * n)),
        sharex=True,
        gridspec_kw={"height_ratios": [1.0, max(1.0, min(4.0, n / 12))]},
    )
    alive = np.maximum((raster >= 0).sum(0), 1)
    ts = np.arange(episode_len)
    for ci, cam in enumerate(cameras):
        uses = np.array(
            [[cam in steps[t] if t < len(steps) else False for t in range(episode_len)] for steps in per_step]
        ).sum(0)
        ax_frac.step(ts, uses / alive, where="post", color=colors[ci % 10], label=cam)
    ax_frac.set_ylim(-0.05, 1.05)
    ax_frac.set_ylabel("fraction of\nepisodes")
    ax_frac.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, title="camera")
    ax_frac.set_title(title or "chosen view over time")

    cmap = ListedColormap(
        [
            "white",
            *[
                colors[(cameras.index(lab) if lab in cameras else len(cameras) + i) % 10]
                for i, lab in enumerate(labels)
            ],
        ]
    )
    ax_ep.imshow(
        raster + 1,
        aspect="auto",
        interpolation="nearest",
        cmap=cmap,
        vmin=0,
        vmax=len(labels),
        extent=(0, episode_len, n - 0.5, -0.5),
    )
    ax_ep.set_yticks(range(n))
    ax_ep.set_yticklabels(
        [f"{r['seed']} {'ok' if r['success'] else 'x'}" for r in records], fontsize=6 if n > 20 else 8
    )
    ax_ep.set_xlabel("control step")
    ax_ep.set_ylabel("episode (seed, outcome)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(i + 1)) for i in range(len(labels))]
    ax_ep.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, title="given view")
    fig.tight_layout()
    return save_figure(fig, path)


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` as a PNG through a temporary file (a reader never sees half a
    picture), and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, format="png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    os.replace(tmp, path)
    return path
