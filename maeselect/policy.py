"""The inference policy: a trained checkpoint behind :class:`maeselect.contract.Policy`.

Usable by the simulator evaluation and by a real robot's driver alike::

    policy = CheckpointPolicy.from_checkpoint("runs/.../last.ckpt")
    views = policy.reset(seed=0)                    # camera(s) to look from first
    while running:
        frames = {v: camera_frame(v) for v in views}  # (H, W, 3) uint8 at policy.image_size
        out = policy.act(Observation(frames, qpos))
        execute(out.actions)                        # (T, A) absolute joint targets
        views = out.next_views                      # MAE-Select: the one camera to move to next

MAE-Select starts from a uniformly random view (paper Sec. 3.3, Inference), then each chunk
predicts both the actions and the next view. Fixed-view baselines always ask for their views.
Normalisation statistics, the camera set, chunk size, image size and task live in the checkpoint.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from maeselect.checkpoints import CheckpointError, rebuild_options
from maeselect.contract import Observation, PolicyOutput, center_crop


class CheckpointPolicy:
    """Closed-loop policy from a :class:`~maeselect.policy_module.PolicyModule` checkpoint.

    Args:
        module: the trained module (EMA weights are copied into it when it has them).
        device: where the networks run.
        seed: seeds the first-view draw and the decoder's sampling noise (reset(seed) re-seeds).
        in_training: the module is being trained (the evaluation callback): act under its EMA
            weights temporarily instead of copying them in for good, and leave its mode alone.
    """

    def __init__(self, module, device: str | torch.device = "cpu", seed: int = 0, in_training: bool = False):
        self.in_training = in_training
        self.module = module if in_training else module.to(device).eval()
        if module.ema is not None and not in_training:
            module.ema.copy_to(module.networks())
            module.ema = None  # the EMA weights are now the module's weights
        if not bool(module.normalizer.fitted):
            raise CheckpointError("the checkpoint carries no normalisation statistics; it cannot act")
        hp = module.hparams
        self.device = torch.device(device)
        self.cameras: list[str] = list(module.cameras)
        self.views: list[str] | None = list(module.views) if module.views is not None else None
        self.image_size: int = int(hp.frame_size)
        self.crop_size: int = int(hp.image_size)
        self.chunk_size: int = int(hp.chunk_size)
        self.task: str | None = hp.task
        self.method: str = module.method
        self._rng = np.random.default_rng(seed)
        self._gen = torch.Generator(device=self.device).manual_seed(seed)
        self.train_seeds: list[int] | None = getattr(module, "_train_seeds", None)
        """Seeds of the training demonstrations (evaluation refuses them), when known."""
        self.checkpoint: str | None = None
        self.choose = None
        """MAE-Select: replaces the selector's argmax (see ``PolicyModule.act``); None: the argmax."""

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu", seed: int = 0) -> CheckpointPolicy:
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"checkpoint {path} does not exist")
        from maeselect.policy_module import PolicyModule

        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        hp = ckpt.get("hyper_parameters", {})
        if hp.get("_class_path", "").rsplit(".", 1)[-1] != "PolicyModule" and "decoder" not in hp:
            raise CheckpointError(
                f"{path} is not a policy checkpoint "
                f"(hyper-parameters of {hp.get('_class_path', 'unknown')}); "
                "an MV-MAE pretraining checkpoint goes into model.init_args.mae_ckpt"
            )
        state = ckpt.get("state_dict", {})
        if not bool(state.get("normalizer.fitted", torch.tensor(False))):
            raise CheckpointError(f"{path} carries no normalisation statistics (normalizer.fitted is false)")
        # The MV-MAE's weights are in this checkpoint: rebuild it from its architecture instead of
        # reading the pretraining file again (which may not exist on this machine).
        overrides = rebuild_options(ckpt)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="MV-MAE is freshly initialised")
            module = PolicyModule.load_from_checkpoint(
                path, map_location="cpu", weights_only=False, **overrides
            )
        policy = cls(module, device=device, seed=seed)
        policy.train_seeds = ckpt.get("maeselect", {}).get("train_seeds")
        policy.checkpoint = str(path)
        return policy

    @property
    def selecting(self) -> bool:
        return self.views is None

    def reset(self, seed: int) -> list[str]:
        """Start an episode: re-seed, and return the camera(s) for the first chunk."""
        self._rng = np.random.default_rng(seed)
        self._gen = torch.Generator(device=self.device).manual_seed(seed)
        if self.selecting:
            return [self.cameras[int(self._rng.integers(len(self.cameras)))]]
        return list(self.views)

    def _frames(self, obs: Observation, names: list[str]) -> torch.Tensor:
        missing = [n for n in names if n not in obs.images]
        if missing:
            raise KeyError(f"observation lacks camera(s) {missing}; it has {sorted(obs.images)}")
        frames = []
        for n in names:
            img = np.asarray(obs.images[n])
            if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                raise ValueError(f"camera {n!r}: expected (H, W, 3) uint8, got {img.shape} {img.dtype}")
            if img.shape[0] != self.image_size or img.shape[1] != self.image_size:
                raise ValueError(
                    f"camera {n!r}: expected {self.image_size}x{self.image_size}, got {img.shape[:2]}"
                )
            frames.append(torch.from_numpy(img).permute(2, 0, 1))
        x = torch.stack(frames)[None].to(self.device).float().div_(255.0)  # (1, n, 3, H, W)
        return center_crop(x, self.crop_size)

    @torch.no_grad()
    def act(self, obs: Observation) -> PolicyOutput:
        names = [n for n in obs.images if n in self.cameras] if self.selecting else list(self.views)
        if self.selecting and len(names) != 1:
            raise ValueError(
                f"MAE-Select acts on exactly one camera; the observation has {sorted(obs.images)}"
            )
        views = self._frames(obs, names)
        ids = torch.tensor([[self.cameras.index(n) for n in names]], device=self.device)
        qpos = torch.as_tensor(np.asarray(obs.qpos, dtype=np.float32), device=self.device)[None]
        qpos = self.module.normalizer.normalize("qpos", qpos)
        if self.in_training:
            was_training = self.module.training
            self.module.eval()
            with self.module.ema_weights():
                actions, next_view = self.module.act(views, ids, qpos, self._gen, self.choose)
            self.module.train(was_training)
        else:
            actions, next_view = self.module.act(views, ids, qpos, self._gen, self.choose)
        nxt = [self.cameras[int(next_view[0])]] if next_view is not None else list(self.views)
        return PolicyOutput(actions=actions[0].cpu().numpy().astype(np.float64), next_views=nxt)
