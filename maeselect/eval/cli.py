"""``python cli.py eval``: closed-loop evaluation of a checkpoint (or of the scripted expert).

    python cli.py eval --ckpt_path runs/.../epoch=0999.ckpt --episodes 50 --out eval/insertion_select
    python cli.py eval --ckpt_path CKPT --views top --out eval/insertion_select_top   # fixed-view row
    python cli.py eval --ckpt_dir runs/.../checkpoints --last 3 --out eval/insertion_select
    python cli.py eval --expert insertion --episodes 10 --out eval/insertion_expert   # the loop's check

``--ckpt_dir`` evaluates the last ``--last`` checkpoints by epoch (``last.ckpt`` counts only when
it is not a copy of one of them) on the same seeds, keeps each one's eval.json and pictures in
``OUT/<checkpoint stem>/`` and writes the best (highest success rate; ties go to the later epoch)
to ``OUT/eval.json``, as the paper reports the best of its last three checkpoints.

Seeds are ``--seed .. --seed + episodes - 1`` (default from 100000), the same for every method.
A rerun with the same arguments resumes from the episodes already in ``OUT``.

eval.json records the checkpoint's training seed as ``train_seed`` (the run's ``seed_everything``,
see :func:`training_seed`; null when unknown), so ``cli.py table`` can pool a row's trainings.
"""

from __future__ import annotations

import argparse
import copy
import re
import sys
from collections.abc import Callable
from pathlib import Path

from maeselect.eval import report as report_lib
from maeselect.eval.rollout import DEFAULT_SEED, REPORT_FILE, VIDEO_SIZE, EvalError, evaluate

EPOCH_RE = re.compile(r"epoch=(\d+)")
TRAIN_SEED_KEY = "seed_everything"
"""The checkpoint entry maeselect.train.RecordTrainSeed writes (not imported: that pulls in Lightning)."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python cli.py eval",
        description="Run a policy checkpoint (or the scripted expert) in closed loop in its simulated task.\n"
        "Writes eval.json (success rate, 95% interval, stage fractions, views used), episodes.jsonl,\n"
        "views.png and, with --video, one mp4 per episode to --out. A rerun resumes.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n" + __doc__.split("\n\n")[1],
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--ckpt_path", "--ckpt-path", dest="ckpt_path", help="a policy checkpoint (.ckpt)")
    src.add_argument(
        "--ckpt_dir",
        "--ckpt-dir",
        dest="ckpt_dir",
        help="a folder of checkpoints: evaluate the last --last of them and report the best",
    )
    src.add_argument(
        "--expert", metavar="TASK", help="evaluate the scripted expert of TASK through the same loop"
    )
    p.add_argument(
        "--last", type=int, default=3, help="with --ckpt_dir: how many of the last checkpoints (3)"
    )
    p.add_argument("--episodes", type=int, default=50, help="number of episodes (50, as the paper)")
    p.add_argument(
        "--out", required=True, help="output folder (eval.json, episodes.jsonl, views.png, videos/)"
    )
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"first evaluation seed ({DEFAULT_SEED})")
    p.add_argument(
        "--views",
        default=None,
        help="'select' (MAE-Select's choice), a camera, or cameras 'a,b' forced on every chunk",
    )
    p.add_argument("--task", default=None, help="the task, when the checkpoint does not name one")
    p.add_argument("--video", action="store_true", help="write an mp4 per episode (all candidate cameras)")
    p.add_argument(
        "--video-cameras",
        default=None,
        help="cameras shown in the videos: the policy's cameras (default), 'all', or 'a,b'",
    )
    p.add_argument(
        "--video-size",
        type=int,
        default=VIDEO_SIZE,
        help=f"side of each camera in the videos ({VIDEO_SIZE} px; the policy still sees its own size)",
    )
    p.add_argument(
        "--temporal-ensemble",
        type=float,
        default=None,
        metavar="K",
        help="ACT's temporal ensembling with weights exp(-K*i) (ACT: 0.01); queries the policy "
        "every step (MAE-Select then selects a view every step)",
    )
    p.add_argument("--device", default="cpu", help="torch device of the policy (cpu, cuda, cuda:1)")
    p.add_argument("--fresh", action="store_true", help="ignore finished episodes in --out (no resume)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--chunk-size", type=int, default=100, help="with --expert: actions per query")
    p.add_argument("--image-size", type=int, default=32, help="with --expert: render size of its frames")
    return p


def checkpoint_epoch(path: Path) -> tuple[int, int]:
    """(epoch, global_step) of a Lightning checkpoint, from its name when it has ``epoch=N``."""
    m = EPOCH_RE.search(path.stem)
    if m and path.name != "last.ckpt":
        return int(m.group(1)), -1
    import torch

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False, mmap=True)
    except Exception as e:  # noqa: BLE001
        raise EvalError(f"cannot read checkpoint {path}: {e}") from e
    if "epoch" not in ckpt:
        raise EvalError(f"{path} has no 'epoch' entry: not a Lightning checkpoint")
    return int(ckpt["epoch"]), int(ckpt.get("global_step", -1))


def training_seed(ckpt_path: str | Path) -> int | None:
    """The training seed (``seed_everything``) of the run that wrote a policy checkpoint, or None.

    Read from the checkpoint (``cli.py fit`` writes it there) or, for checkpoints older than that,
    from the ``config.yaml`` Lightning's CLI saved in the run's log folder (the checkpoint's folder or
    the one above it, ``<log dir>/checkpoints/*.ckpt``).
    """
    import torch
    import yaml

    path = Path(ckpt_path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False, mmap=True)
    except Exception as e:  # noqa: BLE001
        raise EvalError(f"cannot read checkpoint {path}: {e}") from e
    seed = ckpt.get(TRAIN_SEED_KEY) if isinstance(ckpt, dict) else None
    if seed is None:
        for config in (path.parent / "config.yaml", path.parent.parent / "config.yaml"):
            if config.is_file():
                try:
                    seed = (yaml.safe_load(config.read_text()) or {}).get(TRAIN_SEED_KEY)
                except (OSError, yaml.YAMLError):
                    seed = None
                break
    return int(seed) if isinstance(seed, int) and not isinstance(seed, bool) else None


def last_checkpoints(ckpt_dir: str | Path, n: int) -> list[Path]:
    """The last ``n`` checkpoints by epoch in ``ckpt_dir`` (oldest first); last.ckpt only when distinct.

    Looks in ``ckpt_dir`` itself, else in ``ckpt_dir/**/checkpoints`` when that holds one run only.
    """
    root = Path(ckpt_dir)
    if not root.is_dir():
        raise EvalError(f"--ckpt_dir {root} is not a folder")
    if n < 1:
        raise EvalError(f"--last must be >= 1; got {n}")
    files = sorted(root.glob("*.ckpt"))
    if not files:
        found = sorted(root.rglob("*.ckpt"))
        parents = sorted({f.parent for f in found})
        if len(parents) > 1:
            raise EvalError(
                f"{root} holds checkpoints of several runs: {[str(p) for p in parents]}; pick one"
            )
        files = found
    if not files:
        raise EvalError(f"no .ckpt file in {root}")
    named = {f: checkpoint_epoch(f) for f in files if f.name != "last.ckpt"}
    epochs = {e for e, _ in named.values()}
    for f in files:
        if f.name == "last.ckpt":
            epoch = checkpoint_epoch(f)
            if epoch[0] not in epochs:  # a copy of a numbered checkpoint otherwise
                named[f] = epoch
    ordered = sorted(named, key=lambda f: (named[f], f.name))
    return ordered[-n:]


def _make_policy(args, ckpt: Path | None):
    if ckpt is None:
        from maeselect.eval.expert_policy import ExpertPolicy

        views = args.views.split(",") if args.views and args.views != "select" else None
        return ExpertPolicy(args.expert, views=views, chunk_size=args.chunk_size, image_size=args.image_size)
    from maeselect.policy import CheckpointPolicy

    return CheckpointPolicy.from_checkpoint(ckpt, device=args.device, seed=args.seed)


def _evaluate_one(args, ckpt: Path | None, out: Path) -> dict:
    policy = _make_policy(args, ckpt)
    if args.task is None and getattr(policy, "task", None) is None:
        raise EvalError(f"checkpoint {ckpt} names no task; pass --task (one of the registered tasks)")
    result = _run(args, policy, ckpt, out)
    if result.get("complete", True):
        # The expert is no training: null, as for a checkpoint whose seed is unknown.
        result["train_seed"] = None if ckpt is None else training_seed(ckpt)
        report_lib.write_json(out / REPORT_FILE, result)
    return result


def _run(args, policy, ckpt: Path | None, out: Path) -> dict:
    return evaluate(
        policy,
        args.task or policy.task,
        range(args.seed, args.seed + args.episodes),
        out,
        video=args.video,
        views=args.views,
        progress=not args.no_progress,
        temporal_ensemble=args.temporal_ensemble,
        video_cameras=args.video_cameras,
        video_size=args.video_size,
        checkpoint=None if ckpt is None else str(ckpt.resolve()),
        resume=not args.fresh,
    )


def _print(report: dict, where: Path) -> None:
    print(f"\n{where}")
    for line in report_lib.summary_lines(report):
        print("  " + line)


def evaluate_checkpoints(ckpts: list[Path], out: Path, run_one: Callable[[Path, Path], dict]) -> dict:
    """Evaluate each checkpoint into ``out/<stem>/`` with ``run_one(ckpt, folder)`` and write the best
    (highest success rate; ties to the later checkpoint, ``ckpts`` being in epoch order) to
    ``out/eval.json`` with a ``selection`` entry listing every candidate. Returns that report."""
    results = []
    for ckpt in ckpts:
        print(f"\n=== {ckpt}")
        sub = out / ckpt.stem
        results.append((ckpt, sub, run_one(ckpt, sub)))
        _print(results[-1][2], sub / REPORT_FILE)
    best_i = max(range(len(results)), key=lambda i: (results[i][2]["success_rate"], i))
    best_ckpt, best_dir, best = results[best_i]
    best = copy.deepcopy(best)
    best["selection"] = {
        "rule": f"best success rate of the last {len(results)} checkpoint(s); ties to the later",
        "best": best_ckpt.stem,
        "candidates": [
            {
                "checkpoint": str(c),
                "dir": str(d),
                "successes": r["successes"],
                "n_episodes": r["n_episodes"],
                "success_rate": r["success_rate"],
                "ci95": r["ci95"],
            }
            for c, d, r in results
        ],
    }
    # The pictures stay in the checkpoint's folder; point at them from out/.
    if best.get("plot"):
        best["plot"] = f"{best_dir.name}/{best['plot']}"
    for ep in best["episodes"]:
        if ep.get("video"):
            ep["video"] = f"{best_dir.name}/{ep['video']}"
    report_lib.write_json(out / REPORT_FILE, best)
    print(f"\nbest of {len(results)}: {best_ckpt.stem}")
    for c in best["selection"]["candidates"]:
        print(f"  {Path(c['checkpoint']).stem:>20}: {report_lib.format_rate(c)}")
    _print(best, out / REPORT_FILE)
    return best


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        if args.ckpt_dir is None:
            ckpt = Path(args.ckpt_path) if args.ckpt_path else None
            result = _evaluate_one(args, ckpt, out)
            _print(result, out / REPORT_FILE)
        else:
            ckpts = last_checkpoints(args.ckpt_dir, args.last)
            evaluate_checkpoints(ckpts, out, lambda ckpt, sub: _evaluate_one(args, ckpt, sub))
        return 0
    except (EvalError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
