"""MV-MAE pretraining (paper Sec. 3.2, Eq. 1) as a LightningModule, and loading its checkpoint.

    python cli.py fit --config configs/mae/box_in_bin.yaml --config configs/mae/cpu.yaml

The module owns the loss of Eq. 1 (computed by :class:`~maeselect.models.mvmae.MVMAE`), the qpos
normaliser (built from the data module's ``stats`` in :meth:`MAEPretrainModule.setup` and kept in the
checkpoint), AdamW with a per-step linear warm-up and cosine decay, and the reconstruction images.
The joint-training stage rebuilds the MV-MAE from a checkpoint with
:func:`maeselect.models.pretrained.load_mvmae`.

Configuration (LightningCLI): the MV-MAE is a nested ``class_path``::

    model:
      class_path: maeselect.pretrain.MAEPretrainModule
      init_args:
        mae:
          class_path: maeselect.models.mvmae.MVMAE
          init_args: {num_views: 2, image_size: 224, ...}
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
from torch.optim.lr_scheduler import LambdaLR

from maeselect.checkpoints import CHECKPOINT_KEY, MVMAE_CLASS_PATH
from maeselect.models.mvmae import CONSISTENCY_TARGETS, MVMAE
from maeselect.models.pretrained import mvmae_from_config
from maeselect.normalize import MODES, Normalizer

IMAGE_KEY = "val/reconstruction"
VIS_SEED = 1234
"""Seed of the masking drawn for validation loss and images, fixed so epochs are comparable."""


class MAEPretrainModule(pl.LightningModule):
    """Pretrains an :class:`MVMAE` on all views of the demonstrations.

    Args:
        mae: the MV-MAE to train (a nested ``class_path`` in configs). When loaded back with
            ``load_from_checkpoint``, its saved ``{"class_path", "init_args"}`` dict is accepted too.
        cameras: the camera names in view order (linked from ``data.cameras``); checked against the
            data module and the model's ``num_views``.
        lr, weight_decay, betas: AdamW's (paper: betas 0.9/0.95, weight decay 0.05).
        warmup_epochs: epochs (may be fractional) of linear learning-rate warm-up, then cosine decay
            to ``min_lr_ratio * lr`` at the last step, stepped per optimiser step.
        min_lr_ratio: the cosine's floor, as a fraction of ``lr``.
        qpos_norm: ``minmax`` or ``meanstd`` normalisation of s_t (see :mod:`maeselect.normalize`);
            the joint stage should feed the MV-MAE qpos normalised the same way.
        image_log_every_n_epochs: log the reconstruction grid every this many epochs (and at the last);
            0 disables it.
        image_log_samples: samples (rows) in the grid.
        consistency_weight: weight of a cross-view consistency term added to Eq. 1 (*beyond the
            paper*, issue 45): :meth:`MVMAE.cross_view_distance`, the relative distance between the
            contexts of one frame seen from each single camera, so that the decoder learns to make
            C_t the same whichever camera was seen, as the paper assumes it does. 0 (the default, the
            paper) leaves the term out and costs nothing.
        consistency_target: ``"seen"`` (the estimate of each unseen view pulled toward that view's
            tokens when it is seen, detached) or ``"both"`` (the two contexts pulled together, every
            token; it let C_t ignore the image at weight 0.1) or ``"seen_ratio"`` (``"seen"`` over the
            distance between two samples' seen tokens, so that alike contexts pay nothing): see
            :meth:`MVMAE.cross_view_distance`.
        consistency_samples: how many samples of each training batch the term is computed on (its
            V extra context passes cost about twice a masked pass each); None: the whole batch.
        image_size, frame_size, chunk_size, task: linked from the data module by ``maeselect.train``
            (the network's input side = crop or frame, the stored frame side, T, the task id);
            ``image_size`` must equal the MV-MAE's, the others are recorded in the checkpoint.
    """

    def __init__(
        self,
        mae: MVMAE,
        cameras: list[str] | None = None,
        lr: float = 1.5e-4,
        weight_decay: float = 0.05,
        betas: tuple[float, float] = (0.9, 0.95),
        warmup_epochs: float = 5.0,
        min_lr_ratio: float = 0.0,
        qpos_norm: str = "minmax",
        image_log_every_n_epochs: int = 5,
        image_log_samples: int = 4,
        consistency_weight: float = 0.0,
        consistency_target: str = "seen",
        consistency_samples: int | None = None,
        image_size: int | None = None,
        frame_size: int | None = None,
        chunk_size: int | None = None,
        task: str | None = None,
    ):
        super().__init__()
        if isinstance(mae, dict):  # load_from_checkpoint outside the CLI hands back the saved dict
            mae = mvmae_from_config(mae)
        if not isinstance(mae, MVMAE):
            raise TypeError(f"MAEPretrainModule mae must be an MVMAE; got {type(mae).__name__}")
        if qpos_norm not in MODES:
            raise ValueError(f"MAEPretrainModule qpos_norm {qpos_norm!r} is not one of {MODES}")
        if cameras is not None and len(cameras) != mae.num_views:
            raise ValueError(
                f"MAEPretrainModule got {len(cameras)} cameras {list(cameras)} but the MV-MAE has "
                f"num_views={mae.num_views}; set model.init_args.mae.init_args.num_views: {len(cameras)}"
            )
        if image_size is not None and image_size != mae.image_size:
            raise ValueError(
                f"the data module yields {image_size}x{image_size} images (data crop_size, or image_size "
                f"without a crop) but the MV-MAE has image_size={mae.image_size}; set "
                f"model.init_args.mae.init_args.image_size: {image_size}"
            )
        if lr <= 0 or weight_decay < 0 or warmup_epochs < 0 or not 0 <= min_lr_ratio <= 1:
            raise ValueError(
                "MAEPretrainModule needs lr > 0, weight_decay >= 0, warmup_epochs >= 0 and "
                f"min_lr_ratio in [0, 1]; got {lr}, {weight_decay}, {warmup_epochs}, {min_lr_ratio}"
            )
        if consistency_weight < 0 or (consistency_samples is not None and consistency_samples < 1):
            raise ValueError(
                "MAEPretrainModule needs consistency_weight >= 0 and consistency_samples >= 1 (or null "
                f"for the whole batch); got {consistency_weight}, {consistency_samples}"
            )
        if consistency_target not in CONSISTENCY_TARGETS:
            raise ValueError(
                f"MAEPretrainModule consistency_target {consistency_target!r} is not one of "
                f"{CONSISTENCY_TARGETS}"
            )
        self.save_hyperparameters(ignore=["mae"])
        # Saved as the nested class_path dict the CLI writes (not the module), so both the CLI's and a
        # plain load_from_checkpoint rebuild it, and the logger shows the architecture.
        self.save_hyperparameters({"mae": {"class_path": MVMAE_CLASS_PATH, "init_args": dict(mae.config)}})
        self.mae = mae
        self.cameras = list(cameras) if cameras is not None else None
        self.normalizer: Normalizer | None = None
        self._vis_batch: tuple[torch.Tensor, torch.Tensor] | None = None
        self._val_generator: torch.Generator | None = None

    # -- setup and checkpoints -------------------------------------------------------------------
    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        stats = getattr(dm, "stats", None)
        if stats is None:
            if self.normalizer is not None:  # restored from a checkpoint: its statistics suffice
                return
            raise RuntimeError(
                "MAEPretrainModule needs trainer.datamodule.stats (stats.json format of maeselect.normalize) "
                "to normalise qpos; use maeselect.data.ChunkDataModule or a data module that provides it"
            )
        state_dim = len(stats["qpos"]["mean"])
        if state_dim != self.mae.state_dim:
            raise ValueError(
                f"the data's qpos has {state_dim} dimensions but the MV-MAE has "
                f"state_dim={self.mae.state_dim}; "
                f"set model.init_args.mae.init_args.state_dim: {state_dim}"
            )
        self._check_spec(getattr(dm, "spec", None))
        if self.normalizer is None:
            self.normalizer = Normalizer(stats, mode=self.hparams.qpos_norm).to(self.device)
        else:
            self.normalizer.load_stats(stats)

    def _check_spec(self, spec: dict | None) -> None:
        if not spec:
            return
        crop = spec.get("crop_size") or spec.get("image_size")
        if crop is not None and crop != self.mae.image_size:
            raise ValueError(
                f"the data module yields {crop}x{crop} images (crop_size/image_size) but the MV-MAE has "
                f"image_size={self.mae.image_size}; make model.init_args.mae.init_args.image_size equal to "
                "data.init_args.crop_size (or image_size when there is no crop)"
            )
        cams = spec.get("cameras")
        if cams is not None:
            if len(cams) != self.mae.num_views:
                raise ValueError(
                    f"the data module has {len(cams)} cameras {cams} but the MV-MAE has "
                    f"num_views={self.mae.num_views}"
                )
            if self.cameras is not None and list(cams) != self.cameras:
                raise ValueError(f"model cameras {self.cameras} differ from the data module's {cams}")
            self.cameras = list(cams)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[CHECKPOINT_KEY] = {
            "config": dict(self.mae.config),
            "cameras": self.cameras,
            "task": self.hparams.get("task"),
        }

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # The normaliser is built in setup() from the data; a bare load_from_checkpoint has none yet.
        state = checkpoint.get("state_dict", {})
        if self.normalizer is None and "normalizer.qpos_offset" in state:
            dims = {k: int(state[f"normalizer.{k}_offset"].shape[0]) for k in ("qpos", "action")}
            self.normalizer = Normalizer(mode=self.hparams.qpos_norm, dims=dims)
        if self.cameras is None and checkpoint.get(CHECKPOINT_KEY, {}).get("cameras"):
            self.cameras = list(checkpoint[CHECKPOINT_KEY]["cameras"])

    # -- steps -----------------------------------------------------------------------------------
    def _inputs(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(images (B, V, 3, H, W) float [0, 1], qpos (B, S) normalised) of a ChunkBatch."""
        images = batch["images"]
        if images.dtype == torch.uint8:
            images = images.float().div_(255.0)
        if self.normalizer is None:
            raise RuntimeError("MAEPretrainModule.setup() was not run: no qpos normaliser")
        return images, self.normalizer.normalize("qpos", batch["qpos"].float())

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        images, qpos = self._inputs(batch)
        out = self.mae(images, qpos)
        loss = out.loss
        weight = self.hparams.get("consistency_weight", 0.0)
        if weight > 0:
            k = self.hparams.get("consistency_samples") or images.shape[0]
            distance = self.mae.cross_view_distance(images[:k], qpos[:k], self.hparams.consistency_target)
            loss = loss + weight * distance
            self.log("train/mae_loss", out.loss, on_step=True, on_epoch=True, batch_size=images.shape[0])
            self.log(
                "train/cross_view", distance, on_step=True, on_epoch=True, batch_size=min(k, len(images))
            )
        self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=images.shape[0])
        return loss

    def on_validation_epoch_start(self) -> None:
        self._val_generator = torch.Generator(device=self.device).manual_seed(VIS_SEED)

    def validation_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        images, qpos = self._inputs(batch)
        out = self.mae(images, qpos, generator=self._val_generator)
        # val/loss stays Eq. 1 alone, so runs with and without the consistency term compare on it.
        self.log("val/loss", out.loss, on_epoch=True, prog_bar=True, batch_size=images.shape[0])
        if self.hparams.get("consistency_weight", 0.0) > 0:
            distance = self.mae.cross_view_distance(images, qpos, self.hparams.consistency_target)
            self.log("val/cross_view", distance, on_epoch=True, batch_size=images.shape[0])
        if batch_idx == 0:
            k = self.hparams.image_log_samples
            self._vis_batch = (images[:k].detach(), qpos[:k].detach())
        return out.loss

    def on_validation_epoch_end(self) -> None:
        every = self.hparams.image_log_every_n_epochs
        if self._vis_batch is None or every <= 0 or self.trainer.sanity_checking:
            return
        epoch = self.current_epoch
        last = self.trainer.max_epochs is not None and epoch == self.trainer.max_epochs - 1
        if epoch % every and not last:
            return
        images, qpos = self._spread_samples() or self._vis_batch
        self._vis_batch = None
        if self.trainer.is_global_zero:
            self.log_reconstruction(images, qpos)

    def _spread_samples(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Samples spread evenly over the validation set (a batch holds consecutive, near-identical
        frames of one episode), or None when the validation loader has no indexable dataset."""
        loaders = self.trainer.val_dataloaders
        loader = loaders[0] if isinstance(loaders, list | tuple) and loaders else loaders
        dataset = getattr(loader, "dataset", None)
        try:
            n = len(dataset)
            picks = np.linspace(0, n - 1, min(n, self.hparams.image_log_samples)).round().astype(int)
            batch = torch.utils.data.default_collate([dataset[int(i)] for i in picks])
        except Exception:  # not a map-style dataset of ChunkBatch samples: keep the first batch
            return None
        batch = {k: v.to(self.device) if torch.is_tensor(v) else v for k, v in batch.items()}
        return self._inputs(batch)

    @torch.no_grad()
    def log_reconstruction(self, images: torch.Tensor, qpos: torch.Tensor) -> Path:
        """Write the reconstruction grid PNG under the run directory and send it to the logger(s)."""
        generator = torch.Generator(device=images.device).manual_seed(VIS_SEED)
        was_training = self.mae.training
        self.mae.eval()
        out = self.mae(images, qpos, generator=generator)
        self.mae.train(was_training)
        recon = self.mae.reconstruct_images(out.pred, images)
        grid = reconstruction_grid(images, out.mask, recon, self.mae.patch_size, self.cameras)
        path = Path(run_dir(self.trainer)) / "images" / f"reconstruction_epoch{self.current_epoch:04d}.png"
        save_png(grid, path)
        caption = "per view: input | masked input | reconstruction"
        for logger in self.loggers:
            name = type(logger).__name__
            if name == "WandbLogger":
                logger.log_image(key=IMAGE_KEY, images=[grid], caption=[caption], step=self.global_step)
            elif name == "TensorBoardLogger":
                logger.experiment.add_image(IMAGE_KEY, grid, self.global_step, dataformats="HWC")
        return path

    # -- optimisation ----------------------------------------------------------------------------
    def configure_optimizers(self):
        decay, no_decay = [], []
        for name, p in self.mae.named_parameters():
            if not p.requires_grad:
                continue
            # Biases, norms and embeddings are not weights to shrink (as MAE).
            (no_decay if p.ndim < 2 or "embed" in name.split(".")[-1] or "token" in name else decay).append(p)
        hp = self.hparams
        optimizer = torch.optim.AdamW(
            [{"params": decay, "weight_decay": hp.weight_decay}, {"params": no_decay, "weight_decay": 0.0}],
            lr=hp.lr,
            betas=tuple(hp.betas),
        )
        total = self.trainer.estimated_stepping_batches
        epochs = self.trainer.max_epochs
        if math.isfinite(total) and epochs and epochs > 0:
            per_epoch = total / epochs
        else:
            per_epoch = float(self.trainer.num_training_batches)
        warmup = int(round(hp.warmup_epochs * per_epoch))
        schedule = warmup_cosine(warmup, total if math.isfinite(total) else None, hp.min_lr_ratio)
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": LambdaLR(optimizer, schedule), "interval": "step", "frequency": 1},
        }


def warmup_cosine(warmup_steps: int, total_steps: float | None, min_ratio: float = 0.0):
    """Learning-rate factor of step ``s``: linear warm-up to 1 over ``warmup_steps``, then cosine to
    ``min_ratio`` at ``total_steps`` (constant 1 after warm-up when ``total_steps`` is None)."""

    def factor(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        if total_steps is None or total_steps <= warmup_steps:
            return 1.0
        progress = min(1.0, (step - warmup_steps) / (total_steps - warmup_steps))
        return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))

    return factor


# -- images --------------------------------------------------------------------------------------
def reconstruction_grid(
    images: torch.Tensor,
    mask: torch.Tensor,
    recon: torch.Tensor | None,
    patch_size: int,
    cameras: list[str] | None = None,
) -> np.ndarray:
    """A labelled grid: one row per sample, for each view (input, masked input, reconstruction).

    images (K, V, 3, H, W) [0, 1], mask (K, V, N_p) True = removed, recon (K, V, 3, H, W) or None
    -> (rows, cols, 3) uint8. Removed patches are shown grey.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    k, v, _, h, w = images.shape
    g = h // patch_size
    pixel_mask = mask.view(k, v, g, g).repeat_interleave(patch_size, 2).repeat_interleave(patch_size, 3)
    masked = torch.where(pixel_mask[:, :, None], torch.full_like(images, 0.5), images)
    panels = [("input", images), ("masked", masked)] + (
        [("reconstruction", recon)] if recon is not None else []
    )
    names = cameras if cameras is not None and len(cameras) == v else [f"view {i}" for i in range(v)]
    cols = v * len(panels)
    fig = Figure(figsize=(1.6 * cols, 1.6 * k + 0.4), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(k, cols, squeeze=False)
    for r in range(k):
        for vi in range(v):
            for pi, (label, tensor) in enumerate(panels):
                ax = axes[r][vi * len(panels) + pi]
                ax.imshow(
                    tensor[r, vi].permute(1, 2, 0).float().clamp(0, 1).cpu().numpy(), interpolation="nearest"
                )
                ax.set_axis_off()
                if r == 0:
                    ax.set_title(f"{names[vi]}\n{label}", fontsize=8)
    fig.tight_layout(pad=0.3)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def save_png(image: np.ndarray, path: str | Path) -> None:
    """Write ``image`` (H, W, 3) uint8 to ``path`` atomically (temp file, then os.replace)."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".png")
    os.close(fd)
    try:
        iio.imwrite(tmp, image, extension=".png")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def run_dir(trainer: pl.Trainer) -> str:
    """The run's directory, where Lightning's ModelCheckpoint puts ``checkpoints/``:
    ``save_dir/name/version`` of the first logger, else ``default_root_dir``."""
    if trainer.loggers:
        logger = trainer.loggers[0]
        save_dir = logger.save_dir or trainer.default_root_dir
        version = logger.version if isinstance(logger.version, str) else f"version_{logger.version}"
        return os.path.join(save_dir, str(logger.name), version)
    return trainer.default_root_dir
