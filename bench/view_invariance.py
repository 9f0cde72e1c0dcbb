"""How view-invariant is the MV-MAE's context C_t? The paper's premise, measured (issue 45).

The paper (Sec. 3.2) has the MV-MAE's decoder turn one camera's image into an estimate of the whole
scene, so that the context C_t is nearly the same whichever camera was seen. This tool replays the
scripted expert of a task on fresh seeds (from 900000, held out as in ``bench/view_oracle.py``),
renders every camera the MV-MAE knows at every step, and computes C_t (``MVMAE.context``, one camera
given, the decoder's hidden states of every token) for each camera at the chosen steps. It reports
mean relative distances ``|C_a - C_b| / mean(|C_a|, |C_b|)`` (``maeselect.models.mvmae.relative_distance``):

- ``cross_camera``: the same frame, seen from camera a against camera b (what the premise wants small);
- ``cross_frame``: the same camera, the step against the next measured step of the same episode;
- ``cross_episode``: the same camera and step, one episode against another;
- ``view_id_swap``: the same image given with its own view id against another camera's id;
- ``cross_image`` and ``cross_state``: the same camera and step, with only the image (or only the joint
  state s_t) taken from another episode. They tell a context that reads the image from one that
  collapsed onto s_t: a small ``ratio`` means little when ``cross_image`` is near 0 too;
- ``ratio`` = ``cross_camera / cross_episode``: below 1 when two cameras of one frame give contexts
  nearer each other than two episodes seen by one camera. The premise needs it well below 1.

Each figure is computed on several readouts of the same contexts: ``all`` (every token, what the
policy reads), ``block_<camera>`` (the tokens of one camera's block only: the encoding where that
camera was seen, the estimate where it was not), ``mean_pooled`` (the mean over all tokens) and
``view_mean`` (per patch position the mean over the cameras' blocks, ``context_readout: view_mean``).

    python -m bench view_invariance --mae-ckpt bench/mvmae/box_in_cabinet.ckpt --task box_in_cabinet

Writes ``bench/results/view_invariance_<task>.json`` (``--out``). Nothing is trained; at the CPU size
three episodes take well under a minute on one thread.
"""

from __future__ import annotations

import argparse
import hashlib
import shlex
import time
from pathlib import Path

import numpy as np
import torch

from bench.paths import RESULTS

HELDOUT_SEED = 900_000
"""First seed of the fresh episodes: far from the demonstrations' seeds (0 on) and the evaluation's
(100000 on)."""
DEFAULT_STEPS = "0:241:10"
"""Steps 0, 10, ..., 240 (the start of the episode to past the placing of the box tasks)."""
DISTANCES = ("cross_camera", "cross_frame", "cross_episode", "view_id_swap", "cross_image", "cross_state")
PER_CAMERA = DISTANCES[1:]


def parse_steps(text: str) -> list[int]:
    """``"start:stop:step"`` (Python range) or ``"0,20,40"`` -> sorted distinct steps; ValueError naming
    ``--steps`` otherwise."""
    try:
        if ":" in text:
            parts = [int(p) for p in text.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError
            steps = list(range(*parts))
        else:
            steps = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--steps {text!r}: give start:stop[:step] or a comma-separated list") from None
    steps = sorted(set(steps))
    if len(steps) < 2 or steps[0] < 0:
        raise ValueError(f"--steps {text!r}: needs at least two steps, none negative")
    return steps


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load(mae_ckpt: Path):
    """The MV-MAE of a pretraining checkpoint, its cameras, its qpos normaliser and the frame size
    its data module stored (the MV-MAE's input is the centre crop of it, as at evaluation)."""
    from maeselect.checkpoints import CheckpointError
    from maeselect.models.pretrained import load_mvmae
    from maeselect.normalize import Normalizer

    mae, cameras = load_mvmae(mae_ckpt, with_cameras=True)
    ckpt = torch.load(mae_ckpt, map_location="cpu", weights_only=False)
    hp = ckpt.get("hyper_parameters", {})
    state = {k[len("normalizer.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("normalizer.")}
    if "qpos_offset" not in state:
        raise CheckpointError(f"{mae_ckpt} holds no qpos normaliser (normalizer.* in its state_dict)")
    dims = {k: int(state[f"{k}_offset"].shape[0]) for k in ("qpos", "action")}
    normalizer = Normalizer(mode=hp.get("qpos_norm", "minmax"), dims=dims)
    normalizer.load_state_dict(state)
    frame = int(hp.get("frame_size") or mae.image_size)
    return mae.eval(), list(cameras), normalizer, frame


def fresh_frames(
    task_id: str, cameras: list[str], seeds: list[int], steps: list[int], size: int
) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Replay the expert of each seed with the real simulator (``maeselect.sim.collect.record_episode``)
    and keep the measured steps: images (E, T, V, size, size, 3) uint8, qpos (E, T, S) float32, and
    the seeds whose expert did not succeed (kept: the contexts do not need a success)."""
    from maeselect.sim.collect import record_episode
    from maeselect.sim.registry import make

    task = make(task_id)
    try:
        cameras = task.check_cameras(cameras)
        if steps[-1] >= task.episode_len:
            raise ValueError(f"--steps: step {steps[-1]} is past {task_id}'s {task.episode_len} steps")
        images, qpos, failed = [], [], []
        for seed in seeds:
            episode, reason = record_episode(task, seed, cameras, size)
            if steps[-1] >= len(episode):
                raise ValueError(
                    f"--steps: seed {seed}'s episode stopped at step {len(episode)} ({reason}); "
                    f"measure fewer steps than {steps[-1] + 1}"
                )
            if reason is not None:
                failed.append({"seed": seed, "reason": reason})
            images.append(np.stack([episode.images[c][steps] for c in cameras], axis=1))
            qpos.append(episode.qpos[steps])
    finally:
        task.close()
    return np.stack(images), np.stack(qpos), failed


@torch.no_grad()
def contexts(mae, normalizer, images: np.ndarray, qpos: np.ndarray) -> dict[str, torch.Tensor]:
    """C_t of every frame seen from every camera, with its view id swapped, and with the image or the
    state of the next episode (episode ``(e + 1) % E``) at the same step.

    images (E, T, V, F, F, 3) uint8, qpos (E, T, S) physical -> ``own`` (E, T, V, V * N_p, D): camera
    v's frame given as view v; ``swapped`` (E, T, V, V - 1, V * N_p, D): camera v's frame given as
    each other view id, in increasing order; ``other_image`` and ``other_state`` (E, T, V, V * N_p, D).
    """
    from maeselect.contract import center_crop

    e, t, v = images.shape[:3]
    x = torch.from_numpy(images).permute(0, 1, 2, 5, 3, 4).float().div(255.0)
    x = center_crop(x, mae.image_size)  # (E, T, V, 3, H, W)
    x_other = x.roll(1, dims=0).flatten(0, 1)
    x = x.flatten(0, 1)
    q_phys = torch.from_numpy(qpos).float()
    q = normalizer.normalize("qpos", q_phys.flatten(0, 1))
    q_other = normalizer.normalize("qpos", q_phys.roll(1, dims=0).flatten(0, 1))
    n = x.shape[0]
    own, swapped, other_image, other_state = [], [], [], []
    for cam in range(v):
        view = x[:, cam : cam + 1]
        ids = torch.full((n, 1), cam, dtype=torch.long)
        own.append(mae.context(view, ids, q, readout="all"))
        other_image.append(mae.context(x_other[:, cam : cam + 1], ids, q, readout="all"))
        other_state.append(mae.context(view, ids, q_other, readout="all"))
        swapped.append(
            torch.stack(
                [
                    mae.context(view, torch.full((n, 1), other, dtype=torch.long), q, readout="all")
                    for other in range(v)
                    if other != cam
                ],
                dim=1,
            )
            if v > 1
            else torch.zeros(n, 0, *own[-1].shape[1:])
        )
    shape = own[0].shape[1:]
    return {
        "own": torch.stack(own, dim=1).view(e, t, v, *shape),
        "swapped": torch.stack(swapped, dim=1).view(e, t, v, v - 1, *shape),
        "other_image": torch.stack(other_image, dim=1).view(e, t, v, *shape),
        "other_state": torch.stack(other_state, dim=1).view(e, t, v, *shape),
    }


def readouts(cameras: list[str], num_patches: int) -> dict:
    """Name -> function of contexts (..., V * N_p, D) -> (..., K, D): the readouts measured."""
    v = len(cameras)

    def block(i: int):
        return lambda c: c[..., i * num_patches : (i + 1) * num_patches, :]

    out = {"all": lambda c: c}
    out.update({f"block_{cam}": block(i) for i, cam in enumerate(cameras)})
    out["mean_pooled"] = lambda c: c.mean(dim=-2, keepdim=True)
    out["view_mean"] = lambda c: c.unflatten(-2, (v, num_patches)).mean(dim=-3)
    return out


def table(c: dict[str, torch.Tensor], cameras: list[str]) -> dict:
    """The distances of one readout of :func:`contexts`' answer (its tensors with K tokens) -> the mean
    of each distance over its pairs, per camera where one camera is fixed, and ``ratio``."""
    from maeselect.models.mvmae import relative_distance

    own, swapped = c["own"], c["swapped"]
    e, t, v = own.shape[:3]

    def rd(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return relative_distance(a.flatten(0, -3), b.flatten(0, -3))

    cross_camera = [rd(own[:, :, a], own[:, :, b]) for a in range(v) for b in range(a + 1, v)]
    per_cam = {}
    for i, cam in enumerate(cameras):
        mine = own[:, :, i]  # (E, T, K, D)
        episode = [rd(mine[a], mine[b]) for a in range(e) for b in range(a + 1, e)]
        per_cam[cam] = {
            "cross_frame": rd(mine[:, :-1], mine[:, 1:]),
            "cross_episode": torch.cat(episode) if episode else None,
            "view_id_swap": rd(mine[:, :, None].expand_as(swapped[:, :, i]), swapped[:, :, i]),
            "cross_image": rd(mine, c["other_image"][:, :, i]),
            "cross_state": rd(mine, c["other_state"][:, :, i]),
        }

    def mean(parts: list[torch.Tensor | None]) -> float | None:
        parts = [p for p in parts if p is not None]
        return round(float(torch.cat(parts).mean()), 4) if parts else None

    out = {
        "cross_camera": mean(cross_camera),
        **{k: mean([per_cam[cam][k] for cam in cameras]) for k in PER_CAMERA},
        "per_camera": {cam: {k: mean([per_cam[cam][k]]) for k in PER_CAMERA} for cam in cameras},
    }
    num, den = out["cross_camera"], out["cross_episode"]
    out["ratio"] = round(num / den, 3) if num is not None and den else None
    return out


def measure(
    mae_ckpt: str | Path,
    task: str,
    episodes: int = 3,
    steps: list[int] | str = DEFAULT_STEPS,
    seed: int = HELDOUT_SEED,
    seeds: list[int] | None = None,
    command: str | None = None,
) -> dict:
    """The view-invariance figures of the MV-MAE in ``mae_ckpt`` on ``episodes`` fresh expert episodes
    of ``task`` (seeds ``seed, seed + 1, ...``, or exactly ``seeds``), at ``steps`` (a list or the
    ``--steps`` text). Returns the dictionary the tool writes (module docstring)."""
    t0 = time.time()
    path = Path(mae_ckpt)
    steps = parse_steps(steps) if isinstance(steps, str) else sorted(set(int(s) for s in steps))
    seeds = list(seeds) if seeds is not None else list(range(seed, seed + episodes))
    if len(seeds) < 2:
        raise ValueError(f"--episodes {len(seeds)}: needs at least 2 (cross_episode compares two)")
    torch.manual_seed(0)
    mae, cameras, normalizer, frame = load(path)
    if len(cameras) < 2:
        raise ValueError(f"{path}: its MV-MAE knows one camera ({cameras}); nothing to compare")
    images, qpos, failed = fresh_frames(task, cameras, seeds, steps, frame)
    c = contexts(mae, normalizer, images, qpos)
    tables = {
        name: table({k: fn(x) for k, x in c.items()}, cameras)
        for name, fn in readouts(cameras, mae.num_patches).items()
    }
    whole = tables["all"]
    return {
        "task": task,
        "mae_ckpt": str(path),
        "mae_sha256": file_sha256(path),
        "mae_context_readout": mae.context_readout,
        "cameras": cameras,
        "episodes": len(seeds),
        "seeds": seeds,
        "steps": steps,
        "frame_size": frame,
        "image_size": mae.image_size,
        **{k: whole[k] for k in DISTANCES},
        "ratio": whole["ratio"],
        "per_block_ratio": {cam: tables[f"block_{cam}"]["ratio"] for cam in cameras},
        "mean_pooled_ratio": tables["mean_pooled"]["ratio"],
        "view_mean_ratio": tables["view_mean"]["ratio"],
        "readouts": tables,
        "expert_failures": failed,
        "command": command,
        "seconds": round(time.time() - t0, 1),
    }


def main(argv: list[str] | None = None) -> int:
    import sys

    from maeselect.eval.report import write_json

    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m bench view_invariance", description=__doc__.split("\n\n")[0])
    ap.add_argument("--mae-ckpt", required=True, help="an MV-MAE pretraining checkpoint")
    ap.add_argument("--task", required=True, help="the task whose expert is replayed")
    ap.add_argument("--episodes", type=int, default=3, help="fresh expert episodes (3)")
    ap.add_argument(
        "--steps", default=DEFAULT_STEPS, help=f"steps measured, start:stop:step or a list ({DEFAULT_STEPS})"
    )
    ap.add_argument("--seed", type=int, default=HELDOUT_SEED, help=f"first seed ({HELDOUT_SEED})")
    ap.add_argument("--out", help="JSON written (bench/results/view_invariance_<task>.json)")
    args = ap.parse_args(argv)
    if not Path(args.mae_ckpt).is_file():
        ap.error(f"--mae-ckpt {args.mae_ckpt}: no such file")
    from maeselect.sim.registry import TASKS

    if args.task not in TASKS:
        ap.error(f"--task {args.task!r} is not one of {sorted(TASKS)}")
    try:
        steps = parse_steps(args.steps)
    except ValueError as e:
        ap.error(str(e))
    command = "python -m bench view_invariance " + shlex.join(argv)
    result = measure(args.mae_ckpt, args.task, args.episodes, steps, args.seed, command=command)
    out = Path(args.out) if args.out else RESULTS / f"view_invariance_{args.task}.json"
    write_json(out, result)
    print(
        f"{args.task}: cross-camera {result['cross_camera']}, cross-frame {result['cross_frame']}, "
        f"cross-episode {result['cross_episode']}, view-id swap {result['view_id_swap']}, "
        f"cross-image {result['cross_image']}, cross-state {result['cross_state']}; "
        f"ratio {result['ratio']} (blocks {result['per_block_ratio']}, mean-pooled "
        f"{result['mean_pooled_ratio']}, view-mean {result['view_mean_ratio']}) -> {out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
