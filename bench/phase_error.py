"""Offline chunk error per task phase, for several policies looking from one camera (issue 18).

A closed-loop loss in one phase (say, the carry) has two possible sources: the policy predicts that
phase's chunks worse from the demonstrations' own states (a fit problem of training), or it
predicts them as well and still fails once its own earlier chunks have moved it off the
demonstrated states (a closed-loop problem). This script measures the first, per phase, on
held-out demonstrations: for every checkpoint, at every chunk start ``t`` (every ``--stride``-th
step), looking from ``--view``:

- the sampled chunk's L1 to the demonstrated chunk, in physical units (``--samples`` draws, the
  same generator seeds for every policy: the number the closed loop acts on);
- the decoder's training loss with common random numbers (``--draws`` noises and steps, the same
  for every policy).

The phase of a start is the task stage the demonstration had reached before step ``t`` (replayed
in the simulator), as in ``bench/view_oracle.py``, whose held-out demonstrations (seeds from
900000) it shares::

    runs=repro/box_in_bin_disturbance/epochs16/runs
    .venv/bin/python -m bench phase_error --view left --name epochs16 \\
        --ckpt mae_diffusion_left=$runs/mae_diffusion_left/version_0/checkpoints/last.ckpt \\
        --ckpt variant=$runs/mae_select_cf_all_per_view/version_0/checkpoints/last.ckpt

Each policy after the first also gets its per-phase difference to the first (paired by chunk), with
a 95% bootstrap interval over the held-out episodes.

Writes ``bench/results/phase_error_<task>_<name>.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from bench.jsonio import atomic_json
from bench.paths import RESULTS, WORK


def view_ids(module, view: str, b: int):
    """(B, 1) the camera index ``view`` for ``module``, refused where the policy cannot look from it."""
    import torch

    cams = list(module.cameras)
    if view not in cams:
        raise SystemExit(f"--view {view!r}: the policy's cameras are {cams}")
    if not module.selecting:
        own = [cams[int(i)] for i in module.view_ids.flatten()]
        if own != [view]:
            raise SystemExit(f"--view {view!r}: a fixed-view policy of {own} cannot look from it alone")
    return torch.full((b, 1), cams.index(view), dtype=torch.long)


def bootstrap(diff: np.ndarray, episode: np.ndarray, n: int = 2000, seed: int = 0) -> list[float]:
    """95% interval of the mean of ``diff`` (per chunk) with episodes resampled whole."""
    eps = np.unique(episode)
    sums = np.array([diff[episode == e].sum() for e in eps])
    counts = np.array([(episode == e).sum() for e in eps])
    rng = np.random.default_rng(seed)
    draw = rng.integers(len(eps), size=(n, len(eps)))
    means = sums[draw].sum(1) / np.maximum(counts[draw].sum(1), 1)
    return [round(float(x), 5) for x in np.percentile(means, [2.5, 97.5])]


def summary(values: np.ndarray, phase: np.ndarray, stage_names) -> dict:
    """Mean of ``values`` per phase that has chunks."""
    return {s: round(float(values[phase == i].mean()), 5)
            for i, s in enumerate(stage_names) if (phase == i).any()}


def measure(
    policies: dict, view: str, episodes: int, stride: int, draws: int, samples: int, batch: int, work: Path
) -> dict:
    import torch
    from torch.utils.data import default_collate
    from tqdm import tqdm

    from bench.view_oracle import heldout_chunks
    from maeselect.policy_module import seen_camera, to_float

    first = next(iter(policies.values())).module
    hp = first.hparams
    for label, policy in policies.items():
        other = policy.module.hparams
        for key in ("task", "frame_size", "image_size", "chunk_size"):
            if other[key] != hp[key]:
                raise SystemExit(f"--ckpt {label}: {key} {other[key]!r}, the first checkpoint's {hp[key]!r}")
        if list(policy.module.cameras) != list(first.cameras):
            raise SystemExit(f"--ckpt {label}: cameras {policy.module.cameras}, the first's {first.cameras}")
    _, ds, picks, stage_of, stage_names, drift = heldout_chunks(first, episodes, stride, batch, work, False)
    per = {label: {"l1": [], "loss": []} for label in policies}
    phases, episode_of = [], []
    t0 = time.perf_counter()
    for start in tqdm(range(0, len(picks), batch), desc="chunks", unit="batch"):
        b = default_collate([ds[i] for i in picks[start : start + batch]])
        n = b["images"].shape[0]
        phases.append([int(stage_of[int(e)][int(t)]) for e, t in zip(b["episode"], b["t"], strict=True)])
        episode_of.append(b["episode"].numpy())
        keep = ~b["is_pad"].bool()  # (B, T)
        for label, policy in policies.items():
            m = policy.module
            ids = view_ids(m, view, n)
            views = to_float(b["images"])[torch.arange(n)[:, None], ids]
            q, a, pad, _ = m._normalized(b)
            with torch.no_grad():
                ctx = m.observation(views, ids, q)
                losses = []
                for k in range(draws):
                    g = torch.Generator().manual_seed(1000 + k)
                    seen = seen_camera(ids)
                    loss, _ = m.decoder.loss(ctx, q, a, pad, generator=g, reduction="none", view=seen)
                    losses.append(loss)
                l1 = []
                for k in range(samples):
                    g = torch.Generator().manual_seed(2000 + k)
                    chunk, _ = m.act(views, ids, q, g)
                    err = (chunk - b["actions"].float()).abs().mean(-1)  # (B, T)
                    l1.append((err * keep).sum(1) / keep.sum(1).clamp(min=1))
            per[label]["loss"].append(torch.stack(losses).mean(0).numpy())
            per[label]["l1"].append(torch.stack(l1).mean(0).numpy())
    phase = np.concatenate([np.asarray(p) for p in phases])
    episode = np.concatenate(episode_of)
    report: dict = {
        "task": hp.task,
        "view": view,
        "heldout_episodes": episodes,
        "stride": stride,
        "draws": draws,
        "samples": samples,
        "chunks": int(len(phase)),
        "replay_qpos_drift": round(float(drift), 6),
        "seconds": round(time.perf_counter() - t0, 1),
        "chunks_per_phase": {s: int((phase == i).sum()) for i, s in enumerate(stage_names)},
        "policies": {},
    }
    values = {label: {k: np.concatenate(v) for k, v in per[label].items()} for label in policies}
    base = next(iter(policies))
    for label, policy in policies.items():
        rec: dict = {"checkpoint": policy.checkpoint}
        for k, v in values[label].items():
            rec[k] = {"all": round(float(v.mean()), 5), "per_phase": summary(v, phase, stage_names)}
            if label != base:
                # Paired: the same chunks and random numbers, so the noise of the draws cancels.
                diff = v - values[base][k]
                rec[k]["minus_" + base] = {
                    s: {"mean": round(float(diff[phase == i].mean()), 5),
                        "ci95": bootstrap(diff[phase == i], episode[phase == i])}
                    for i, s in enumerate(stage_names)
                    if (phase == i).any()
                }
        report["policies"][label] = rec
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", action="append", required=True, help="'label=checkpoint', once per policy")
    ap.add_argument("--view", required=True, help="the camera every policy looks from")
    ap.add_argument("--name", required=True, help="result name: bench/results/phase_error_<task>_<name>.json")
    ap.add_argument("--episodes", type=int, default=10, help="held-out demonstrations (10)")
    ap.add_argument("--stride", type=int, default=5, help="take chunk starts t divisible by this (5)")
    ap.add_argument("--draws", type=int, default=4, help="common random draws of the training loss (4)")
    ap.add_argument("--samples", type=int, default=2, help="sampled chunks per start for the L1 (2)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1, for beside training fits)")
    ap.add_argument("--work", default=str(WORK), help="where the held-out demonstrations go")
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    from bench.filmstrip import labelled
    from maeselect.policy import CheckpointPolicy

    specs = [labelled(s) for s in a.ckpt]
    if len({label for label, _ in specs}) != len(specs):
        raise SystemExit(f"--ckpt: labels must differ; got {[label for label, _ in specs]}")
    policies = {label: CheckpointPolicy.from_checkpoint(path) for label, path in specs}
    report = measure(policies, a.view, a.episodes, a.stride, a.draws, a.samples, a.batch, Path(a.work))
    report["command"] = "python -m bench phase_error " + " ".join(argv if argv is not None else sys.argv[1:])
    out = RESULTS / f"phase_error_{report['task']}_{a.name}.json"
    atomic_json(out, report, indent=2)
    for label, rec in report["policies"].items():
        phases = ", ".join(f"{s} {v:.4f}" for s, v in rec["l1"]["per_phase"].items())
        print(f"{label}: chunk L1 {rec['l1']['all']:.4f} ({phases})")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
