"""Closed-loop headroom of view choice: drive one policy with hand-made camera schedules (issue 18, 2.4).

If no schedule of cameras beats the best fixed camera in closed loop, no selector can do better
with the same policy. The policy is a view-choosing checkpoint (best: the view-agnostic policy,
MAE-Select trained with its selector never switched on, so it acts on every camera); its own
choice is replaced by a schedule:

- ``fixed:<cam>``: that camera on every chunk (the fixed-view rows of this policy);
- ``grasp:<a>><b>``: camera ``a`` until the policy's chunk closes the gripper, ``b`` from the next
  chunk on (the gripper is the last action dimension; "closed" is below the centre of its
  training-statistics range). Only what a deployed policy knows is used;
- ``time:<k>:<a>><b>``: ``a`` for the first ``k`` chunks, then ``b``;
- with ``--then-ckpt``, a grasp or time schedule hands over to a second policy at its switch: the
  first policy acts on ``a``, the second on ``b`` (two fixed-camera policies, e.g. Diffusion
  Policy left until the grasp, then Diffusion Policy top);
- ``expert:<k>:<cam>``: the task's scripted expert acts for the first ``k`` chunks (the frames
  are still taken from ``cam``), then the policy on ``cam``. Not a deployable schedule: it asks
  how the policy does once its first chunks are right, i.e. whether those chunks are where it
  loses. ``expert:<k>:hold`` is its control: the expert's first ``k`` chunks, then the arm holds
  the expert's last action (what the expert's chunks achieve without the policy).

    .venv/bin/python -m bench view_schedule --ckpt <last.ckpt> --schedules 'fixed:top,grasp:top>left'

Each schedule is evaluated on the same seeds (default 100000..100049) and written to
``bench/results/view_schedule_<task>_<name>.json`` as soon as it finishes (a rerun skips finished
schedules of the same checkpoint, by its sha256: a retrained row at the same path runs again).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bench.jsonio import atomic_json
from bench.paths import RESULTS, WORK
from bench.reproduce import file_sha256
from maeselect.checkpoints import run_name
from maeselect.eval.report import outcome


class Scheduled:
    """A view-choosing policy whose next camera comes from a schedule instead of its selector."""

    def __init__(self, policy, spec: str, then_policy=None):
        self.policy, self.spec = policy, spec
        self.then_policy = then_policy
        cams = list(policy.cameras)
        kind, _, rest = spec.partition(":")
        self.hold = False
        if kind == "fixed":
            self.first = self.then = rest
            self.switch = None
        elif kind == "expert":
            k, _, cam = rest.partition(":")
            self.hold = cam == "hold"
            cam = cams[0] if self.hold else cam
            self.k, self.first, self.then, self.switch = int(k), cam, cam, "expert"
        elif kind in ("grasp", "time"):
            self.k = None
            if kind == "time":
                k, _, rest = rest.partition(":")
                self.k = int(k)
            self.first, _, self.then = rest.partition(">")
            self.switch = kind
        else:
            raise SystemExit(
                f"--schedules {spec!r}: give fixed:<cam>, grasp:<a>><b>, time:<k>:<a>><b> or expert:<k>:<cam>"
            )
        if then_policy is not None and self.switch not in ("grasp", "time"):
            raise SystemExit(f"--then-ckpt needs a grasp: or time: schedule, not {spec!r}")
        # The camera after the switch belongs to the policy that acts then.
        then_cams, whose = (list(then_policy.cameras), "--then-ckpt ") if then_policy else (cams, "")
        for cam, among, owner in ((self.first, cams, ""), (self.then, then_cams, whose)):
            if cam not in among:
                msg = f"camera {cam!r} is not among the {owner}policy's {among}"
                raise SystemExit(f"--schedules {spec!r}: {msg}")
        # The normaliser's centre of the gripper action: the middle of its range with min-max scaling.
        self.closed_below = float(policy.module.normalizer.action_offset[-1])
        self.expert = None
        if self.switch == "expert":
            from maeselect.eval.expert_policy import ExpertPolicy

            self.expert = ExpertPolicy(policy.task, [self.first], policy.chunk_size, policy.image_size)

    def __getattr__(self, name):
        return getattr(self.policy, name)

    @property
    def selecting(self) -> bool:
        return True

    def reset(self, seed: int) -> list[str]:
        self.policy.reset(seed)
        if self.then_policy is not None:
            self.then_policy.reset(seed)
        if self.expert is not None:
            self.expert.reset(seed)
        self.chunks, self.switched = 0, False
        return [self.first]

    def act(self, obs):
        if self.expert is not None and self.chunks < self.k:
            self.chunks += 1
            out = self.expert.act(obs)
            self.last_action = np.asarray(out.actions)[-1]
            return out
        if self.hold:
            from maeselect.contract import PolicyOutput

            self.chunks += 1
            return PolicyOutput(np.repeat(self.last_action[None], self.policy.chunk_size, 0), [self.first])
        acting = self.then_policy if self.switched and self.then_policy is not None else self.policy
        out = acting.act(obs)
        self.chunks += 1
        if self.switch == "grasp":
            self.switched = self.switched or bool(np.asarray(out.actions)[:, -1].min() < self.closed_below)
        elif self.switch == "time":
            self.switched = self.chunks >= self.k
        out.next_views = [self.then if self.switched else self.first]
        return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", required=True, help="a view-choosing policy checkpoint")
    ap.add_argument("--schedules", required=True, help="comma-separated schedules (see the module doc)")
    ap.add_argument("--name", help="result name (default: the run folder's name)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=100_000, help="first evaluation seed (100000)")
    ap.add_argument("--work", default=str(WORK), help="where the evaluations' folders go")
    ap.add_argument(
        "--then-ckpt",
        help="a second policy that acts after the switch of a grasp: or time: schedule (a handoff between "
        "two fixed-camera policies, e.g. Diffusion Policy left, then Diffusion Policy top)",
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1: one episode's policy gains little from more, and beside training fits "
        "more threads than free cores made each episode about 30x slower, measured)",
    )
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    from maeselect.eval.rollout import evaluate
    from maeselect.policy import CheckpointPolicy

    policy = CheckpointPolicy.from_checkpoint(a.ckpt)
    task = policy.task
    then_policy = CheckpointPolicy.from_checkpoint(a.then_ckpt) if a.then_ckpt else None
    if then_policy is not None and then_policy.task != task:
        raise SystemExit(f"--then-ckpt is a {then_policy.task!r} policy; --ckpt is {task!r}")
    name = a.name or run_name(a.ckpt)
    out = RESULTS / f"view_schedule_{task}_{name}.json"
    done = json.loads(out.read_text()) if out.exists() else {}
    # Schedules already run are kept only for the same weights: a row trained again writes its
    # checkpoint to the same path, so the path alone would keep the old policy's results.
    shas = {
        "ckpt_sha256": file_sha256(Path(a.ckpt)),
        "then_ckpt_sha256": file_sha256(Path(a.then_ckpt)) if a.then_ckpt else None,
    }
    if (
        done.get("checkpoint") != a.ckpt
        or done.get("then_checkpoint") != a.then_ckpt
        or any(done.get(k) != v for k, v in shas.items())
        or done.get("seeds") != [a.seed, a.seed + a.episodes - 1]
    ):
        done = {
            "checkpoint": a.ckpt,
            "then_checkpoint": a.then_ckpt,
            **shas,
            "task": task,
            "seeds": [a.seed, a.seed + a.episodes - 1],
            "schedules": {},
        }
    for spec in a.schedules.split(","):
        if spec in done["schedules"]:
            continue
        wrapped = Scheduled(policy, spec, then_policy)
        folder = Path(a.work) / task / "eval" / f"{name}@{spec.replace(':', '_').replace('>', '-')}"
        rep = evaluate(
            wrapped,
            task,
            range(a.seed, a.seed + a.episodes),
            folder,
            progress=True,
            resume=False,
            checkpoint=a.ckpt,
        )
        done["schedules"][spec] = outcome(rep)
        done["command"] = "python -m bench view_schedule " + " ".join(
            argv if argv is not None else sys.argv[1:]
        )
        atomic_json(out, done, indent=2)
        print(f"{spec}: {rep['successes']}/{rep['n_episodes']} {rep['ci95']}", flush=True)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
