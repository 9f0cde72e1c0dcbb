"""Can the imitation loss tell the cameras apart, and does the selector's signal say so? (issue 18, Part 2)

For a trained view-choosing policy (MAE-Select, or the view-agnostic policy whose selector never
trained) and held-out demonstrations of its task, every chunk pair (t, t+T) gives:

1. **The counterfactual oracle.** The next chunk's action loss under every camera,
   ``L^v = L_action(t+T | C^v_{t+T})``, with common random numbers: the same ``--draws`` diffusion
   noises and steps (or CVAE latents) for every camera of a chunk, averaged. Per task phase
   (the stage the demonstration had reached at t+T, replayed in the simulator): how often each
   camera is the better one, and the loss of always taking the per-chunk best camera against the
   best fixed camera.
2. **The straight-through signal.** What the paper's estimator tells psi about switching from
   camera c to v: ``dL/dy_v - dL/dy_c = <dL/do, O^v - O^c>`` (pixel space) and
   ``<dL/dC, C^v - C^c>`` (context space), against the true difference ``L^v - L^c`` of (1):
   correlation, sign agreement, and (pixel space) the correlation with the mean-intensity term
   ``mean(dL/do) * sum(O^v - O^c)``.
3. **Ground truth against the predicted chunk.** The selector reads a_{t:t+T-1}: the ground truth in
   training, the decoder's own chunk at run time. How often the two give the same camera, and how
   often each picks the oracle's camera (only for a policy whose selector trained).

    ckpt=repro/box_in_bin/runs/mae_agnostic/version_0/checkpoints/last.ckpt
    .venv/bin/python -m bench view_oracle --ckpt $ckpt

Writes ``bench/results/view_oracle_<task>_<name>.json`` and a picture beside it. The held-out
demonstrations (seeds from 900000, never used for training or evaluation) are collected once into
``repro/<task>/heldout``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from bench.jsonio import atomic_json
from bench.paths import RESULTS, WORK
from maeselect.checkpoints import run_name
from maeselect.eval.plots import save_figure

HELDOUT_SEED = 900_000


def heldout_data(task: str, cameras: list[str], size: int, episodes: int, work: Path) -> Path:
    """Collect (once) ``episodes`` held-out demonstrations at the policy's frame size."""
    from maeselect.sim.collect import collect

    out = work / task / "heldout"
    collect(
        task,
        out,
        episodes=episodes,
        cameras=cameras,
        image_size=size,
        seed=HELDOUT_SEED,
        workers=1,
        progress=False,
    )
    return out


def replay_stages(task: str, infos) -> tuple[list[np.ndarray], float]:
    """Per episode, the task stage reached before each step (the demonstration replayed in the
    simulator from its seed, without rendering), and the largest qpos deviation from the recording."""
    from maeselect.sim import registry

    env = registry.make(task)
    stages, worst = [], 0.0
    try:
        for info in infos:
            env.reset(int(info.attrs["seed"]), cameras=())
            reached, per_step = 0, []
            for t, action in enumerate(info.action):
                worst = max(worst, float(np.abs(env.get_qpos() - info.qpos[t]).max()))
                per_step.append(reached)
                reached = max(reached, int(env.step(action).reward))
            stages.append(np.asarray(per_step))
    finally:
        env.close()
    return stages, worst


class Heldout(NamedTuple):
    """Held-out chunks of one task, with the stage each demonstration had reached at every step."""

    dir: Path
    dataset: object  # ChunkPairDataset
    picks: list[int]  # dataset indices of every stride-th chunk start
    stage_of: dict[int, np.ndarray]  # episode id -> stage before each step
    stage_names: tuple[str, ...]
    drift: float  # largest qpos deviation of the replay from the recording


def heldout_chunks(module, episodes: int, stride: int, batch: int, work: Path, pairs: bool) -> Heldout:
    """The held-out chunks of ``module``'s task at its frame size and cameras."""
    from maeselect.data import ChunkDataModule
    from maeselect.sim import registry

    hp = module.hparams
    cams = list(module.cameras)
    data = heldout_data(hp.task, cams, int(hp.frame_size), episodes, work)
    dm = ChunkDataModule(
        str(data),
        cameras=cams,
        chunk_size=int(hp.chunk_size),
        image_size=int(hp.frame_size),
        crop_size=int(hp.image_size) if hp.image_size != hp.frame_size else None,
        random_crop=False,
        pairs=pairs,
        val_fraction=0.0,
        batch_size=batch,
        num_workers=0,
        task=hp.task,
    )
    dm.prepare_data()
    dm.setup("fit")
    ds = dm.train_set
    stage_names = ("start", *registry.task_class(hp.task).reward_stages)
    stages, drift = replay_stages(hp.task, [dm.episode_infos[i] for i in dm.train_ids])
    stage_of = dict(zip(dm.train_ids, stages, strict=True))
    picks = [i for i in range(len(ds)) if int(ds.index[i][1]) % stride == 0]
    return Heldout(data, ds, picks, stage_of, stage_names, drift)


def corr(a: np.ndarray, b: np.ndarray) -> float | None:
    if len(a) < 3 or a.std() == 0 or b.std() == 0:
        return None
    return round(float(np.corrcoef(a, b)[0, 1]), 3)


def agree(a: np.ndarray, b: np.ndarray) -> float | None:
    keep = (a != 0) & (b != 0)
    return round(float((np.sign(a[keep]) == np.sign(b[keep])).mean()), 3) if keep.any() else None


@torch.no_grad()
def camera_losses(module, contexts: list[torch.Tensor], nxt: tuple, seeds: list[int]) -> torch.Tensor:
    """(draws, V, B) next-chunk losses, the same random numbers for every camera of a draw."""
    from maeselect.models.objectives import Counterfactual, NextChunk

    chunk = NextChunk(*nxt, images=None, encode=None, contexts=None, context_of=None)
    stack = torch.stack(contexts, dim=1)
    return torch.stack(
        [Counterfactual().camera_losses(module.decoder, stack, chunk, seed=s).T for s in seeds]
    )


def ste_signal(module, images: torch.Tensor, contexts: list[torch.Tensor], nxt: tuple, seed: int, c: int):
    """The estimator's per-camera gradient ``dL/dy`` (B, V) at a one-hot choice ``c``, in pixel and in
    context space, and ``dL/do`` (B, 3, H, W) of the chosen image."""
    from maeselect.models.selector import select_view

    qpos, actions, is_pad = nxt
    b, v = images.shape[:2]
    out = {}
    with torch.enable_grad():
        y = torch.nn.functional.one_hot(torch.full((b,), c), v).float().requires_grad_(True)
        o = select_view(y, images)
        seen = torch.full((b,), c)
        ctx = module.observation(o.unsqueeze(1), seen[:, None], qpos)
        loss, _ = module.decoder.loss(
            ctx, qpos, actions, is_pad, generator=torch.Generator().manual_seed(seed), reduction="none",
            view=seen,
        )
        out["pixel"], out["dL_do"] = torch.autograd.grad(loss.sum(), [y, o])
        y2 = y.detach().clone().requires_grad_(True)
        stack = torch.stack(contexts, dim=1)
        mixed = (y2[:, :, None, None] * stack).sum(1)
        loss2, _ = module.decoder.loss(
            mixed, qpos, actions, is_pad, generator=torch.Generator().manual_seed(seed), reduction="none",
            view=seen,
        )
        (out["context"],) = torch.autograd.grad(loss2.sum(), [y2])
    return out


def measure(ckpt: str, episodes: int, draws: int, stride: int, batch: int, work: Path) -> dict:
    from torch.utils.data import default_collate

    from maeselect.policy import CheckpointPolicy
    from maeselect.policy_module import to_float

    policy = CheckpointPolicy.from_checkpoint(ckpt)
    module = policy.module
    if not module.selecting:
        raise SystemExit(f"{ckpt} is a fixed-view policy ({module.method}); give a view-choosing one")
    # The pixel-space signal needs dL/do through the MV-MAE: run it with autograd even if it trained
    # frozen (the same forward), and without a context cache (nothing here is a training frame).
    module.observation.frozen = False
    if hasattr(module.observation, "cache"):
        module.observation.cache = None
    hp = module.hparams
    cams = list(module.cameras)
    held = heldout_chunks(module, episodes, stride, batch, work, pairs=True)
    data, ds, picks, stage_of, stage_names, drift = held
    trained_selector = int(module.stage) >= 2
    rows: dict[str, list] = {k: [] for k in ("phase", "L", "L0", "pix", "ctx", "mean_term", "gt", "pred")}
    t0 = time.perf_counter()
    from tqdm import tqdm

    for start in tqdm(range(0, len(picks), batch), desc="chunk pairs", unit="batch"):
        b = default_collate([ds[i] for i in picks[start : start + batch]])
        q, a, pad, _ = module._normalized(b)
        nq, na, npad, _ = module._normalized(b, "next_")
        nxt = (nq, na, npad)
        images = to_float(b["next_images"])
        n = images.shape[0]
        with torch.no_grad():
            ctxs = [
                module.observation(images[:, v : v + 1], torch.full((n, 1), v), nq) for v in range(len(cams))
            ]
        base = int(torch.randint(0, 2**31, (1,)))
        losses = camera_losses(module, ctxs, nxt, [base + k for k in range(draws)])  # (K, V, B)
        rows["L"].append(losses.mean(0).T.numpy())  # (B, V)
        rows["L0"].append(losses[0].T.numpy())
        t_next = (b["t"] + int(hp.chunk_size)).tolist()
        rows["phase"].append(
            np.array([stage_of[int(e)][t] for e, t in zip(b["episode"].tolist(), t_next, strict=True)])
        )
        # The estimator's view of switching from each camera c to each other camera v.
        pix, ctx, mean_term = [], [], []
        for c in range(len(cams)):
            sig = ste_signal(module, images, ctxs, nxt, base, c)
            grad_mean = sig["dL_do"].mean(dim=(1, 2, 3))
            for v in range(len(cams)):
                if v != c:
                    pix.append((c, v, (sig["pixel"][:, v] - sig["pixel"][:, c]).numpy()))
                    ctx.append((c, v, (sig["context"][:, v] - sig["context"][:, c]).numpy()))
                    diff = (images[:, v] - images[:, c]).sum(dim=(1, 2, 3))
                    mean_term.append((c, v, (grad_mean * diff).numpy()))
        rows["pix"].append(pix)
        rows["ctx"].append(ctx)
        rows["mean_term"].append(mean_term)
        if trained_selector:
            with torch.no_grad():
                gt, pred = [], []
                imgs_t = to_float(b["images"])
                for u in range(len(cams)):
                    c_t = module.observation(imgs_t[:, u : u + 1], torch.full((n, 1), u), q)
                    gt.append(module.selector(c_t, a).argmax(-1).numpy())
                    chunk = module.decoder.sample(
                        c_t, q, generator=torch.Generator().manual_seed(base), view=torch.full((n,), u)
                    )
                    pred.append(module.selector(c_t, chunk).argmax(-1).numpy())
                rows["gt"].append(np.stack(gt, 1))
                rows["pred"].append(np.stack(pred, 1))
    L = np.concatenate(rows["L"])
    L0 = np.concatenate(rows["L0"])
    phase = np.concatenate(rows["phase"])
    report = {
        "checkpoint": ckpt,
        "task": hp.task,
        "method": module.method,
        "selector_trained": trained_selector,
        "cameras": cams,
        "heldout": {
            "dir": str(data),
            "episodes": episodes,
            "first_seed": HELDOUT_SEED,
            "replay_max_qpos_deviation": round(drift, 6),
        },
        "chunk_pairs": int(len(L)),
        "stride": stride,
        "draws": draws,
        "wall_s": round(time.perf_counter() - t0, 1),
        "phases": {},
    }
    fixed = L.mean(0)
    for name, mask in [("all", np.ones(len(L), bool))] + [
        (stage_names[s], phase == s) for s in range(len(stage_names))
    ]:
        if not mask.any():
            continue
        Lm = L[mask]
        best = Lm.argmin(1)
        report["phases"][name] = {
            "n": int(mask.sum()),
            "best_fraction": {c: round(float((best == i).mean()), 3) for i, c in enumerate(cams)},
            "mean_loss": {c: round(float(Lm[:, i].mean()), 5) for i, c in enumerate(cams)},
            "oracle_loss": round(float(Lm.min(1).mean()), 5),
            "best_fixed_overall": {
                "camera": cams[int(fixed.argmin())],
                "loss": round(float(Lm[:, int(fixed.argmin())].mean()), 5),
            },
            "best_fixed_here": {
                "camera": cams[int(Lm.mean(0).argmin())],
                "loss": round(float(Lm.mean(0).min()), 5),
            },
            "single_draw_agrees_with_mean": round(float((L0[mask].argmin(1) == best).mean()), 3),
        }
    # The straight-through signal against the true loss differences.
    sig = {}
    for space in ("pix", "ctx"):
        est, true, true0, mean_t = [], [], [], []
        for bi, per_pair in enumerate(rows[space]):
            lo = sum(len(x) for x in rows["L"][:bi])
            for (c, v, s), (_, _, m) in zip(per_pair, rows["mean_term"][bi], strict=True):
                idx = slice(lo, lo + len(s))
                est.append(s)
                true.append(L[idx, v] - L[idx, c])
                true0.append(L0[idx, v] - L0[idx, c])
                mean_t.append(m)
        est, true, true0, mean_t = (np.concatenate(x) for x in (est, true, true0, mean_t))
        entry = {
            "corr_with_true_difference": corr(est, true),
            "sign_agreement": agree(est, true),
            "corr_with_same_draw_difference": corr(est, true0),
            "sign_agreement_same_draw": agree(est, true0),
            "median_abs_signal": float(np.median(np.abs(est))),
            "median_abs_true_difference": float(np.median(np.abs(true))),
        }
        if space == "pix":
            entry["corr_with_mean_intensity_term"] = corr(est, mean_t)
        sig["pixel" if space == "pix" else "context"] = entry
    report["straight_through"] = sig
    if trained_selector:
        gt, pred = np.concatenate(rows["gt"]), np.concatenate(rows["pred"])
        best = L.argmin(1)[:, None]
        report["selector_gt_vs_predicted_chunk"] = {
            "same_choice": round(float((gt == pred).mean()), 3),
            "gt_picks_oracle": round(float((gt == best).mean()), 3),
            "predicted_picks_oracle": round(float((pred == best).mean()), 3),
        }
    return report


def picture(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    phases = [p for p in report["phases"] if p != "all"]
    cams = report["cameras"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
    bottom = np.zeros(len(phases))
    for c in cams:
        vals = np.array([report["phases"][p]["best_fraction"][c] for p in phases])
        a1.bar(phases, vals, bottom=bottom, label=f"{c} better")
        bottom += vals
    a1.set_ylim(0, 1)
    a1.set_title("which camera gives the lower next-chunk loss", fontsize=9)
    a1.legend(fontsize=7)
    width = 0.8 / (len(cams) + 1)
    x = np.arange(len(phases))
    for i, c in enumerate(cams):
        a2.bar(x + i * width, [report["phases"][p]["mean_loss"][c] for p in phases], width, label=c)
    a2.bar(
        x + len(cams) * width,
        [report["phases"][p]["oracle_loss"] for p in phases],
        width,
        label="per-chunk best",
        color="k",
    )
    a2.set_xticks(x + width * len(cams) / 2, phases)
    a2.set_title("mean next-chunk loss", fontsize=9)
    a2.legend(fontsize=7)
    fig.suptitle(
        f"{report['task']}: {run_name(report['checkpoint'])} ({report['chunk_pairs']} chunk pairs)",
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", required=True, help="a view-choosing policy checkpoint")
    ap.add_argument("--name", help="result name (default: the run folder's name)")
    ap.add_argument("--episodes", type=int, default=10, help="held-out demonstrations (10)")
    ap.add_argument("--draws", type=int, default=8, help="common random draws per chunk (8)")
    ap.add_argument("--stride", type=int, default=5, help="take chunk starts t divisible by this (5)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--work", default=str(WORK), help="where the held-out demonstrations go")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.manual_seed(a.seed)
    report = measure(a.ckpt, a.episodes, a.draws, a.stride, a.batch, Path(a.work))
    name = a.name or run_name(a.ckpt)
    report["command"] = "python -m bench view_oracle " + " ".join(argv if argv is not None else sys.argv[1:])
    out = RESULTS / f"view_oracle_{report['task']}_{name}.json"
    atomic_json(out, report, indent=2)
    picture(report, out.with_suffix(".png"))
    print(json.dumps({k: report[k] for k in ("phases", "straight_through")}, indent=1))
    print(f"wrote {out} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
