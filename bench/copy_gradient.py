"""Does a camera's copy, trained beside another camera's, get the gradient of that camera alone?

The per-camera MAE-Select rows of issue 18 (a phi and a decoder per camera, the counterfactual
objective with ``train_views: all``) are meant to train each camera's copy on the loss that
MAE-Diffusion on the chunk pairs gives its one camera, at a constant fraction of its weight: every
action term is a mean over the V cameras, and L_MAE has weight lambda2 over the copy's 1/V of the
batch. A constant factor leaves Adam's step as it is. Yet the copies lose the carry that the
one-camera policies make (BENCHMARKS.md).

This measures the gradients themselves. Both modules get the same weights: ``--one``'s (its EMA
weights, the ones evaluated), or with ``--at`` another one-camera checkpoint's (the copy itself,
taken out by ``bench/copy_swap.py``), also put into ``--joint``'s copy of ``--camera``. On the same
training batches (``--joint``'s run configuration) and ``--draws`` draws of the training noise each
(diffusion noise and steps, dropout, state dropout), for every loss term and part of the policy
(the MV-MAE encoder, its reconstruction decoder, the action decoder):

- ``ratio``: the norm of the copy's mean gradient over the one-camera policy's, against the
  ``expected`` constant of the two configurations (1/V for an action term under ``all``, times the
  ratio of the two lambdas; lambda2's ratio for L_MAE);
- ``cosine`` of the two mean gradients, against ``floor``: the cosine between the mean gradients of
  two halves of one policy's own draws (what the draws' noise alone leaves of a perfect match);
- ``snr``: each policy's mean gradient norm over the root-mean-square deviation of a single draw
  (Adam divides by the root of the mean square: a noisier gradient of the same mean takes smaller
  steps along it);
- for the whole L_total, ``clip``: the mean factor by which a norm clip at the run's
  ``gradient_clip_val`` shrinks each module's step.

    run=repro/box_in_bin_disturbance/epochs16/runs
    .venv/bin/python bench/copy_gradient.py --camera left \\
        --joint $run/mae_select_cf_all_per_view_indep_s2/version_0/checkpoints/last.ckpt \\
        --one $run/mae_diffusion_left_pairs/version_0/checkpoints/last.ckpt

Writes ``bench/results/copy_gradient_<task>_<joint run>.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from maeselect.checkpoints import run_name  # noqa: E402
from maeselect.compose import as_copy, from_copy  # noqa: E402
from maeselect.eval.report import write_json  # noqa: E402

RESULTS = ROOT / "bench" / "results"
TERMS = ("action", "next_action", "mae")
"""The terms of L_total (Eq. 5) that reach a camera's copy: L_action(t), L_action(t+T), L_MAE."""


def part(name: str) -> str:
    """The part of a one-camera policy a parameter ``name`` belongs to."""
    if name.startswith("decoder."):
        return "action_decoder"
    if name.startswith("observation.mae.decoder_") or name == "observation.mae.mask_token":
        return "mae_decoder"
    return "encoder" if name.startswith("observation.") else "other"


def weights(module) -> dict[str, float]:
    """Each term's weight in L_total."""
    hp = module.hparams
    return {"action": 1.0, "next_action": float(hp.lambda1), "mae": float(hp.lambda2)}


def expected(joint, one) -> dict[str, float]:
    """The constant the copy's gradient should be of the one-camera policy's, term by term."""
    hj, ho, v = joint.hparams, one.hparams, len(joint.cameras)
    share = 1.0 / v  # a mean over cameras, or (drawn) the expected share of samples
    return {
        "action": share,
        "next_action": share * float(hj.lambda1) / float(ho.lambda1),
        "mae": float(hj.lambda2) / float(ho.lambda2),
    }


def grads(module, batch: dict, params: dict[str, torch.nn.Parameter], seed: int, clip: float | None):
    """Per term, the gradient (flattened per part) of its weighted loss on ``params``; and the clip
    factor of the module's whole L_total step."""
    torch.manual_seed(seed)
    out = module.losses(batch)
    names = list(params)
    res: dict[str, dict[str, torch.Tensor]] = {}
    w = weights(module)
    for term in TERMS:
        if term not in out:
            continue
        g = torch.autograd.grad(
            w[term] * out[term], list(params.values()), retain_graph=True, allow_unused=True
        )
        by_part: dict[str, list[torch.Tensor]] = {}
        for n, gi, p in zip(names, g, params.values(), strict=True):
            by_part.setdefault(part(n), []).append((gi if gi is not None else torch.zeros_like(p)).flatten())
        res[term] = {k: torch.cat(v) for k, v in by_part.items()}
    res["total"] = {k: sum(res[t][k] for t in res) for k in next(iter(res.values()))}
    every = [p for p in module.parameters() if p.requires_grad]
    g_all = torch.autograd.grad(out["total"], every, allow_unused=True)
    norm = torch.sqrt(sum((gi.double() ** 2).sum() for gi in g_all if gi is not None))
    factor = min(1.0, clip / float(norm)) if clip else 1.0
    return res, factor


def cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a.double(), b.double(), dim=0))


def summary(draws_j: list, draws_o: list, want: dict[str, float]) -> dict:
    """The ratio, cosine, floor and snr of every term and part (see the module doc)."""

    def stats(draws: list, term: str, p: str):
        x = torch.stack([d[term][p].double() for d in draws])  # (draws, P)
        mean = x.mean(0)
        half = len(draws) // 2
        spread = (x - mean).pow(2).sum(1).mean().sqrt()
        return mean, cosine(x[:half].mean(0), x[half:].mean(0)), float(mean.norm() / spread.clamp_min(1e-30))

    out = {}
    if len(set(want.values())) == 1:  # every term scaled alike: so is their sum
        want = {**want, "total": next(iter(want.values()))}
    for term in (*TERMS, "total"):
        if term not in draws_j[0] or term not in draws_o[0]:
            continue
        out[term] = {}
        for p in draws_o[0][term]:
            mj, floor_j, snr_j = stats(draws_j, term, p)
            mo, floor_o, snr_o = stats(draws_o, term, p)
            if float(mo.norm()) == 0.0:
                continue
            out[term][p] = {
                "ratio": float(mj.norm() / mo.norm()),
                "expected": want.get(term),
                "cosine": cosine(mj, mo),
                "floor": min(floor_j, floor_o),
                "snr": {"copy": snr_j, "one": snr_o},
            }
    return out


def measure(
    joint_ckpt: str, one_ckpt: str, camera: str, config: Path, batches: int, draws: int, at: str | None = None
) -> dict:
    from maeselect.data import ChunkDataModule
    from maeselect.policy import CheckpointPolicy

    one = CheckpointPolicy.from_checkpoint(one_ckpt).module.train()
    joint = CheckpointPolicy.from_checkpoint(joint_ckpt).module
    if camera not in joint.cameras or list(one.views or []) != [camera]:
        raise SystemExit(f"--camera {camera!r}: --one must see it alone (it sees {one.views})")
    if at is not None:  # other weights of the same one-camera policy (e.g. a copy taken out)
        weights_of = CheckpointPolicy.from_checkpoint(at).module
        if list(weights_of.views or []) != [camera]:
            raise SystemExit(f"--at {at}: a policy of {camera!r} alone (bench/copy_swap.py writes one)")
        one.load_state_dict(weights_of.state_dict())
    v = joint.cameras.index(camera)
    state = joint.state_dict()
    state.update(as_copy(one.state_dict(), v))  # the copy now has --one's weights
    joint.load_state_dict(state)
    joint.set_stage(int(joint.stage))  # psi trains in stage two, and its gradient counts in the clip
    joint.train()
    run = yaml.safe_load(config.read_text())
    data = {**run["data"]["init_args"], "num_workers": 0}
    dm = ChunkDataModule(**data)
    dm.prepare_data()
    dm.setup("fit")
    clip = run.get("trainer", {}).get("gradient_clip_val")
    copy_params = from_copy(dict(joint.named_parameters()), v)
    one_params = {n: p for n, p in one.named_parameters() if p.requires_grad}
    copy_params = {n: copy_params[n] for n in one_params}
    per_batch, clips = [], {"copy": [], "one": []}
    torch.manual_seed(0)
    loader = iter(dm.train_dataloader())
    for b in range(batches):
        batch = next(loader)
        dj, do = [], []
        for d in range(draws):
            g, f = grads(joint, batch, copy_params, 1000 * b + d, clip)
            dj.append(g)
            clips["copy"].append(f)
            g, f = grads(one, batch, one_params, 1000 * b + d, clip)
            do.append(g)
            clips["one"].append(f)
        per_batch.append(summary(dj, do, expected(joint, one)))
        print(f"batch {b + 1}/{batches}: total {json.dumps(per_batch[-1]['total'])}", flush=True)
    return {
        "task": joint.hparams.task,
        "camera": camera,
        "joint": joint_ckpt,
        "one": one_ckpt,
        "at": at or one_ckpt,
        "joint_stage": int(joint.stage),
        "batches": batches,
        "draws": draws,
        "gradient_clip_val": clip,
        "clip": {k: sum(x) / len(x) for k, x in clips.items()},
        "per_batch": per_batch,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--joint", required=True, help="a per-camera MAE-Select checkpoint")
    ap.add_argument("--one", required=True, help="a policy of --camera alone, same task and sizes")
    ap.add_argument("--camera", required=True)
    ap.add_argument("--at", help="take both policies' weights from this one-camera checkpoint (--one's)")
    ap.add_argument(
        "--config", help="the run configuration whose data to use (default: --joint's config.yaml)"
    )
    ap.add_argument("--batches", type=int, default=4)
    ap.add_argument("--draws", type=int, default=16, help="noise draws per batch (16)")
    ap.add_argument("--name", help="result name (default: --joint's run folder)")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    config = Path(a.config) if a.config else Path(a.joint).parents[1] / "config.yaml"
    if not config.is_file():
        raise SystemExit(f"--config {config} does not exist (give the run's config.yaml)")
    report = measure(a.joint, a.one, a.camera, config, a.batches, a.draws, a.at)
    report["command"] = "python bench/copy_gradient.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    out = RESULTS / f"copy_gradient_{report['task']}_{a.name or run_name(a.joint)}.json"
    write_json(out, report)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
