"""Evaluate a LeRobot policy checkpoint in maeselect's simulator, on our evaluation seeds.

A thin adapter: :class:`LeRobotPolicy` wraps a policy trained by ``lerobot-train`` (ACT, Diffusion
Policy, anything with ``select_action``) in the :class:`maeselect.contract.Policy` protocol, and
:func:`maeselect.eval.rollout.evaluate` runs it exactly as it runs our checkpoints: the same task,
seeds, chunk execution and eval.json (success with its Wilson interval, reward-stage fractions).

Inference goes through LeRobot's own path, as ``lerobot-eval`` does: the saved preprocessor
(batching, normalisation with the training statistics), ``policy.select_action`` and the saved
postprocessor (unnormalisation). A chunk is ``n_action_steps`` calls of ``select_action`` on the
chunk's first observation, after ``policy.reset()``: LeRobot predicts a chunk when its action queue
is empty and reads the observation only then, so these are the actions its own rollout executes.
Only policies with one observation step are taken (ACT always; our Diffusion Policy row), since a
maeselect observation is one frame a chunk.

Run with the peer venv (``make peers``), from the repository root (so that ``maeselect`` imports from
the checkout: the peer venv does not install it):

    bench/peers/lerobot/.venv/bin/python -m bench lerobot_evaluate \\
        --checkpoint repro/peers/phone_on_base/runs/act/checkpoints/last/pretrained_model \\
        --task phone_on_base --data repro/peers/phone_on_base/data --out eval_out/lerobot_act

Cameras and the frame size come from the checkpoint's input features (``observation.images.<cam>``,
shape (3, H, W)); frames are rendered at H. ``--data`` (the HDF5 demonstrations the export came from)
supplies the training seeds, which the evaluation seeds must not overlap.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from maeselect.contract import Observation, PolicyOutput  # noqa: E402  (after the environment)

IMAGE_PREFIX = "observation.images."
STATE_KEY = "observation.state"


class LeRobotPolicy:
    """A LeRobot ``pretrained_model`` folder as a :class:`maeselect.contract.Policy`.

    Args:
        checkpoint: a ``pretrained_model`` folder written by ``lerobot-train`` (config.json,
            model.safetensors, policy_preprocessor.json, policy_postprocessor.json).
        task: the task it was trained on (checked against the evaluated task).
        train_seeds: the seeds of its demonstrations (the evaluation refuses overlapping seeds);
            None: unknown (the evaluation warns that it cannot check).
    """

    selecting = False

    def __init__(self, checkpoint: str | Path, task: str | None = None, train_seeds=None):
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        path = Path(checkpoint)
        if not (path / "config.json").is_file():
            raise SystemExit(
                f"--checkpoint {path}: no config.json; expected a lerobot-train pretrained_model folder "
                f"(OUT/checkpoints/<step>/pretrained_model)"
            )
        cfg = PreTrainedConfig.from_pretrained(path)
        if int(getattr(cfg, "n_obs_steps", 1)) != 1:
            raise SystemExit(
                f"--checkpoint {path}: n_obs_steps = {cfg.n_obs_steps}; the adapter gives a policy one "
                f"observation a chunk, so it takes policies trained with --policy.n_obs_steps=1 only"
            )
        cfg.device = "cpu"
        self.config = cfg
        self.policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
        self.policy.eval()
        self.pre, self.post = make_pre_post_processors(
            policy_cfg=cfg,
            pretrained_path=str(path),
            preprocessor_overrides={"device_processor": {"device": "cpu"}},
        )
        images = {k: f for k, f in cfg.input_features.items() if k.startswith(IMAGE_PREFIX)}
        if not images:
            raise SystemExit(f"--checkpoint {path}: the policy reads no {IMAGE_PREFIX}<camera> feature")
        sizes = {tuple(f.shape[1:]) for f in images.values()}
        if len(sizes) != 1 or len(next(iter(sizes))) != 2 or len(set(next(iter(sizes)))) != 1:
            raise SystemExit(
                f"--checkpoint {path}: camera shapes {sorted(sizes)}; the adapter needs one square size"
            )
        self.method = f"lerobot_{cfg.type}"
        self.checkpoint = str(path)
        self.task = task
        self.train_seeds = None if train_seeds is None else tuple(int(s) for s in train_seeds)
        self.cameras = [k[len(IMAGE_PREFIX) :] for k in images]
        self.views = list(self.cameras)
        self.image_size = int(next(iter(sizes))[0])
        self.chunk_size = int(cfg.n_action_steps)
        state = cfg.input_features.get(STATE_KEY)
        self.state_dim = int(state.shape[0]) if state is not None else None
        self.action_dim = int(cfg.output_features["action"].shape[0])

    def reset(self, seed: int) -> list[str]:
        self.policy.reset()
        torch.manual_seed(int(seed))  # Diffusion Policy's sampling noise: reproducible per seed
        return list(self.views)

    def _batch(self, obs: Observation) -> dict:
        batch = {STATE_KEY: torch.as_tensor(np.asarray(obs.qpos, dtype=np.float32))[None]}
        for cam in self.cameras:
            img = obs.images[cam]
            if img.shape != (self.image_size, self.image_size, 3) or img.dtype != np.uint8:
                raise ValueError(
                    f"camera {cam!r}: frame {img.shape} {img.dtype}; the policy wants "
                    f"({self.image_size}, {self.image_size}, 3) uint8"
                )
            # LeRobot's image convention: (B, 3, H, W) float in [0, 1], as its video decoder yields.
            batch[IMAGE_PREFIX + cam] = torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255.0
        batch["task"] = [""]
        return self.pre(batch)

    @torch.no_grad()
    def act(self, obs: Observation) -> PolicyOutput:
        batch = self._batch(obs)
        # An empty queue makes the first select_action predict the chunk from this observation; the
        # next n_action_steps - 1 calls pop the rest of it.
        self.policy.reset()
        actions = [self.post(self.policy.select_action(dict(batch)))[0] for _ in range(self.chunk_size)]
        return PolicyOutput(actions=torch.stack(actions).double().numpy(), next_views=list(self.views))


def train_seeds_of(data: str | Path | None) -> list[int] | None:
    """The seeds in ``data/meta.json`` (written by ``cli.py collect``); None (unknown) without ``data``."""
    if data is None:
        return None
    meta = Path(data) / "meta.json"
    try:
        return [int(s) for s in json.loads(meta.read_text())["seeds"]]
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise SystemExit(f"--data {data}: cannot read the demonstrations' seeds from {meta} ({e})") from e


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    p.add_argument("--checkpoint", required=True, help="a lerobot-train pretrained_model folder")
    p.add_argument("--task", required=True, help="the maeselect task to evaluate in")
    p.add_argument("--out", required=True, help="folder for eval.json and episodes.jsonl")
    p.add_argument("--episodes", type=int, default=50, help="evaluation episodes (default 50)")
    p.add_argument("--seed", type=int, default=100000, help="first evaluation seed (default 100000)")
    p.add_argument("--data", default=None, help="the HDF5 demonstrations it was trained on (their seeds)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    from maeselect.eval.rollout import EvalError, evaluate

    policy = LeRobotPolicy(a.checkpoint, task=a.task, train_seeds=train_seeds_of(a.data))
    seeds = range(a.seed, a.seed + a.episodes)
    try:
        # plot=False: views.png needs matplotlib, which the peer venv lacks (and one fixed view says nothing)
        report = evaluate(policy, a.task, seeds, a.out, progress=not a.no_progress, plot=False)
    except EvalError as e:
        raise SystemExit(f"error: {e}") from e
    print(
        f"{policy.method} on {a.task}: {report['successes']}/{report['n_episodes']} "
        f"ci95 {report['ci95']} stages {report['stage_fractions']}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
