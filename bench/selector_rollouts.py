"""Train a policy's selector from closed-loop episodes, then evaluate it (issue 18, a selector signal
that sees closed-loop failures; the method: :mod:`maeselect.eval.selector_rollouts`).

The policy is a view-choosing checkpoint whose phi and theta stay as they are (best: the
one policy for every view, whose selector never trained). Its selector's argmax is evaluated
before and after on the same seeds (default 100000..100049); training rolls out other seeds
(default from 200000), each ``--runs`` times.

    .venv/bin/python -m bench selector_rollouts \
        --ckpt repro/box_in_bin/runs/mae_agnostic_heads/version_0/checkpoints/last.ckpt

Writes ``bench/results/selector_rollouts_<task>_<name>.json`` after every update (a rerun starts
again), its learning curve as ``..._curve.png``, the trained selector's cameras per chunk and
phase as ``..._views.png``, and the trained checkpoint next to the input
(``selector_rollouts_<name>.ckpt``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from bench.jsonio import atomic_json
from bench.paths import RESULTS, WORK
from maeselect.checkpoints import run_name
from maeselect.eval.plots import save_figure
from maeselect.eval.report import outcome


def plot_curve(history: list[dict], cameras: list[str], path: Path, title: str) -> None:
    """Mean return and each camera's share of the draws, per update."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [h["update"] for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
    a.plot(x, [h["mean_return"] for h in history], marker="o", ms=3)
    a.set(xlabel="update", ylabel="mean highest stage reached", title="return")
    for cam in cameras:
        b.plot(x, [h["view_share"][cam] for h in history], marker="o", ms=3, label=cam)
    b.set(xlabel="update", ylabel="share of the drawn cameras", ylim=(0, 1), title="views drawn")
    b.legend()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", required=True, help="the view-choosing checkpoint whose selector trains")
    ap.add_argument(
        "--name", help="result name (default: the run folder's name, + _floor<f>, + _after: --credit after)"
    )
    ap.add_argument("--updates", type=int, default=25, help="selector updates (25)")
    ap.add_argument("--runs", type=int, default=4, help="runs of each training seed (4)")
    ap.add_argument("--seeds-per-update", type=int, default=4, help="training seeds per update (4)")
    ap.add_argument("--lr", type=float, default=1e-3, help="Adam's step size for psi (1e-3)")
    ap.add_argument(
        "--floor", type=float, default=0.0, help="each camera's least probability in a training draw (0)"
    )
    ap.add_argument(
        "--credit",
        choices=("episode", "after"),
        default="episode",
        help="what a choice is credited with: its episode's return, or what the episode gained after it",
    )
    ap.add_argument("--train-seed", type=int, default=200_000, help="first training seed (200000)")
    ap.add_argument("--episodes", type=int, default=50, help="evaluation episodes (50)")
    ap.add_argument("--seed", type=int, default=100_000, help="first evaluation seed (100000)")
    ap.add_argument("--work", default=str(WORK), help="where the evaluations' folders go")
    a = ap.parse_args(argv)
    from tqdm import tqdm

    from maeselect.eval.rollout import evaluate
    from maeselect.eval.selector_rollouts import save_with_selector, train_selector
    from maeselect.policy import CheckpointPolicy
    from maeselect.sim import registry

    policy = CheckpointPolicy.from_checkpoint(a.ckpt)
    task_id = policy.task
    name = a.name or (
        run_name(a.ckpt)
        + (f"_floor{a.floor:g}" if a.floor else "")
        + ("_after" if a.credit == "after" else "")
    )
    out = RESULTS / f"selector_rollouts_{task_id}_{name}.json"
    eval_seeds = range(a.seed, a.seed + a.episodes)
    train_seeds = list(range(a.train_seed, a.train_seed + a.updates * a.seeds_per_update))
    if set(train_seeds) & set(eval_seeds):
        raise SystemExit(
            f"--train-seed {a.train_seed}: the training seeds overlap the evaluation seeds "
            f"{a.seed}..{a.seed + a.episodes - 1}"
        )
    settings = {
        k: getattr(a, k)
        for k in ("updates", "runs", "seeds_per_update", "lr", "floor", "credit", "train_seed")
    }
    res = {
        "checkpoint": a.ckpt,
        "task": task_id,
        "seeds": [a.seed, a.seed + a.episodes - 1],
        "settings": settings,
        "command": " ".join(["python -m bench selector_rollouts", *(sys.argv[1:] if argv is None else argv)]),
        "history": [],
    }
    folder = Path(a.work) / task_id / "eval"
    rep = evaluate(policy, task_id, eval_seeds, folder / f"{name}@select_untrained", resume=False)
    res["before"] = outcome(rep)
    print(f"untrained selector: {rep['successes']}/{rep['n_episodes']} {rep['ci95']}", flush=True)
    atomic_json(out, res, indent=2)

    task = registry.make(task_id)
    bar = tqdm(total=a.updates, desc="selector updates", unit="update")
    t0 = time.perf_counter()

    def on_update(summary: dict) -> None:
        res["history"].append(summary)
        res["train_wall_s"] = round(time.perf_counter() - t0, 1)
        atomic_json(out, res, indent=2)
        bar.update(1)
        bar.set_postfix(ret=summary["mean_return"], **{c: s for c, s in summary["view_share"].items()})

    train_selector(
        policy,
        task,
        train_seeds,
        runs=a.runs,
        seeds_per_update=a.seeds_per_update,
        lr=a.lr,
        floor=a.floor,
        credit=a.credit,
        seed=a.train_seed,
        on_update=on_update,
    )
    bar.close()
    trained = Path(a.ckpt).with_name(f"selector_rollouts_{name}.ckpt")
    save_with_selector(a.ckpt, trained, policy.module, {**settings, "from": a.ckpt})
    # Evaluate what was saved, reloaded: the checkpoint a user would deploy.
    again = CheckpointPolicy.from_checkpoint(trained)
    rep = evaluate(again, task_id, eval_seeds, folder / f"{name}@select_rollouts", resume=False)
    res["after"] = outcome(rep)
    res["trained_checkpoint"] = str(trained)
    atomic_json(out, res, indent=2)
    views = folder / f"{name}@select_rollouts" / "views.png"
    if views.exists():  # the trained selector's cameras per chunk and phase, beside the curve
        shutil.copyfile(views, out.with_name(out.stem + "_views.png"))
    curve = out.with_name(out.stem + "_curve.png")
    plot_curve(res["history"], list(policy.cameras), curve, f"{task_id}: {name}")
    print(f"after {a.updates} updates: {rep['successes']}/{rep['n_episodes']} {rep['ci95']}; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
