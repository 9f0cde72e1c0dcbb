"""The policy LightningModule: Algorithm 1 of the paper, and the fixed-view baselines.

One module serves every method of Tables 1-3; the method is a configuration of three parts:

====================  ===============  ==================  ===================
method                observation      decoder             views / selector
====================  ===============  ==================  ===================
Diffusion Policy      ``resnet``       DiffusionDecoder    fixed ``views``
MAE-Diffusion         ``mae_context``  DiffusionDecoder    fixed ``views``
MAE-Encoder           ``mae_encoder``  DiffusionDecoder    fixed ``views``
ACT                   ``resnet``       ACTDecoder          fixed ``views``
MAE-ACT               ``mae_context``  ACTDecoder          fixed ``views``
MAE-Select            ``mae_context``  either              ``selector``
DP-Select (not paper) ``resnet``       one per camera      ``selector``
====================  ===============  ==================  ===================

DP-Select gives every camera its own ResNet and decoder (``phi_per_view``, ``decoder_per_view``):
one Diffusion Policy per camera under one selector (``configs/<task>_dp_select.yaml``).

With a selector (MAE-Select), a training step follows Algorithm 1 on a chunk pair (D_t, D_{t+T}):

1. v_t ~ U(V); C_t = g(f(o_t^{v_t}), s_t); L_action(t).
2. c_hat = softmax(pi_psi(C_t, a_{t:t+T-1})); y = c_hat + sg(onehot(argmax c_hat) - c_hat).
3. o_{t+T} = y . O_{t+T}; C_{t+T} = g(f(o_{t+T}), s_{t+T}); L_action(t+T).
4. L_total = L_action(t) + lambda1 L_action(t+T) + lambda2 L_MAE  (Eq. 5; lambda1 = 2, lambda2 = 1).

With ``chunk_t_views: all`` (not the paper's) step 1's L_action(t) is the mean over every camera's
context of o_t, while the selector still reads C_t of the drawn v_t.

A fixed-view baseline trains on chunk t alone (its data has ``pairs: false``). Given chunk pairs
(``data.pairs: true``, a diagnostic, not a paper method) it trains Eq. 5 without a selector: chunk
t+T from the same views, at weight lambda1, on the same sample index MAE-Select uses.

Steps 2-3 are the selector objective (``objective``, :mod:`maeselect.models.objectives`): the
paper's straight-through estimator by default, or the exact per-camera comparison
(``counterfactual``). What reaches which parameters:

- theta (decoder) and phi (MV-MAE) learn from L_total. With the straight-through estimator, the
  selector reads C_t undetached, so lambda1 L_action(t+T) reaches phi also through psi's input (the
  chain rule of L_total); no other term does. With ``phi_views`` (a diagnostic) only the named
  cameras' action losses reach phi; the others train theta only. With ``phi_per_view`` every
  camera has its own copy of phi, trained by its own samples' action losses and its share of L_MAE.
- psi (selector) learns from lambda1 L_action(t+T) through the estimator, or from the
  counterfactual cross-entropy alone (which reads a detached C_t).
- The anti-collapse terms (``entropy_weight``, ``balance_weight``) are not part of L_total: they
  are computed from a second selector pass on a detached C_t, so they reach psi only.

Two stages (paper Sec. 4.3): in stage one only imitation trains: the selector is frozen and the
second chunk's view is drawn uniformly at random (so both views' contexts are trained before the
selector starts relying on them). :class:`maeselect.stage.SelectorStage` switches to stage two at
``stage_two_at * max_epochs`` (default half), and the stage is saved in checkpoints.

Actions and qpos arrive in physical units (the batch contract) and are normalised here by a
:class:`~maeselect.normalize.Normalizer` filled from the data module's statistics and saved in
every checkpoint; an EMA copy of the weights is kept for evaluation (Diffusion Policy's schedule).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import lightning as L
import torch
from torch import nn
from torchmetrics import MeanMetric

from maeselect.checkpoints import CheckpointError
from maeselect.contract import ChunkBatch
from maeselect.models.decoders.base import ActionDecoder
from maeselect.models.decoders.per_view import PerViewDecoder
from maeselect.models.ema import EMA
from maeselect.models.objectives import Exploration, NextChunk, build_objective
from maeselect.models.observation import build_observation
from maeselect.models.selector import ViewSelector, load_balance, usage_entropy
from maeselect.normalize import Normalizer

DecoderFactory = Callable[[int, int, int, int], ActionDecoder]
"""(context_dim, state_dim, action_dim, chunk_size) -> action decoder."""
SelectorFactory = Callable[[int, int, int, int], ViewSelector]
"""(context_dim, action_dim, chunk_size, num_views) -> viewpoint selector."""
CHUNK_T_VIEWS = ("drawn", "all")


def _demo_seeds(datamodule) -> list[int] | None:
    """Seeds of the simulated demonstrations behind ``datamodule`` (from its meta.json), if known."""
    import json
    from pathlib import Path

    data_dir = getattr(datamodule, "hparams", {}).get("data_dir")
    meta = Path(data_dir) / "meta.json" if data_dir else None
    if meta is None or not meta.is_file():
        return None
    seeds = json.loads(meta.read_text()).get("seeds")
    return [int(s) for s in seeds] if seeds is not None else None


def to_float(images: torch.Tensor) -> torch.Tensor:
    """uint8 images (any shape) -> float in [0, 1] on their device (images travel as uint8)."""
    return images.float().div_(255.0) if images.dtype == torch.uint8 else images


def seen_camera(view_ids: torch.Tensor) -> torch.Tensor | None:
    """The decoder's ``view`` for ``view_ids`` (B, n): each sample's camera (B,) when it sees one,
    None when it sees several at once."""
    return view_ids[:, 0] if view_ids.shape[1] == 1 else None


class PolicyModule(L.LightningModule):
    """Trains an action decoder (and, for MAE-Select, a viewpoint selector) on chunk batches.

    Args:
        decoder: the action decoder (class_path + options).
        observation: ``mae_context`` | ``mae_encoder`` | ``resnet`` (see the table above).
        mae_ckpt: the MV-MAE pretraining checkpoint (MAE observations); null builds a fresh MV-MAE
            from ``mvmae`` options (smoke tests and CPU overlays only: it warns).
        mvmae: MVMAE options when ``mae_ckpt`` is null; resnet: ResNetEncoder options.
        freeze_mae: keep the MV-MAE fixed (the paper fine-tunes it): contexts under ``no_grad``, no
            L_MAE. With the straight-through estimator it needs ``objective_args: {space: context}``.
        context_cache: with a frozen MV-MAE, compute each frame's context once and keep it in RAM
            (needs a deterministic crop: ``data.random_crop: false``).
        mark_visible: flag the seen view's tokens of C_t for the decoder (MV-MAE observations; off by
            default, the paper): see :class:`~maeselect.models.observation.MAEContext`.
        decoder_per_view: build the decoder once per camera and let each sample's camera choose
            which one acts (off by default: the paper shares one decoder); see
            :class:`~maeselect.models.decoders.per_view.PerViewDecoder`.
        phi_per_view: one copy of the observation encoder (the pretrained MV-MAE, or the ResNet)
            per camera, each trained by its own camera's samples (off by default: the paper shares
            phi); see
            :class:`~maeselect.models.per_view_observation.PerViewObservation`.
        phi_views: the cameras whose samples' action losses train the observation encoder (phi, the
            MV-MAE); a sample seen from another camera reaches its decoder through a detached context,
            so it trains theta only. Null (the default, the paper): every camera. L_MAE is untouched.
            A diagnostic: whether one phi serving every camera costs the camera it serves best.
        chunk_t_views: which cameras' L_action(t) trains theta and phi with a selector: ``drawn``
            (the default, Algorithm 1: the one view v_t drawn for the sample) or ``all`` (the mean
            over every camera, so each camera learns chunk t from every sample; C_t for the selector
            is still v_t's). Not the paper's; with ``phi_per_view`` and the counterfactual objective's
            ``train_views: all`` it trains each camera's copy on every sample's chunk t, and in stage
            two on every sample's chunk t+T too (stage one draws one camera for chunk t+T).
        objective: the selector objective, ``straight_through`` (the paper) or ``counterfactual``;
            objective_args: its options.
        selector: the viewpoint selector; null for the fixed-view baselines.
        views: the fixed camera subset a baseline sees at every step (e.g. ``[top]`` or
            ``[top, left]``); must be null with a selector (it chooses among all ``cameras``).
        cameras, chunk_size, image_size, frame_size, task: linked from the data module.
        state_dim, action_dim: the robot's qpos and action dimensions (checked against the data).
        normalization: of the actions: ``minmax`` (diffusion, to [-1, 1]) or ``meanstd`` (ACT); qpos is
            always min-max scaled, as in MV-MAE pretraining.
        lambda1, lambda2: weights of L_action(t+T) and L_MAE in L_total. With ``lambda1: 0`` stage one
            does not compute chunk t+T at all (a policy for every view trained on chunk t alone). A
            fixed-view baseline uses lambda1 only when its data yields chunk pairs.
        stage_two_at: fraction of max_epochs after which the selector trains.
        temperature, gumbel, epsilon: how a training choice is drawn from the selector's logits
            (off by default: the paper's argmax), for every objective.
        entropy_weight, balance_weight: anti-collapse terms on view usage (off by default); they
            train psi only.
        state_dropout: in training, the fraction of samples whose qpos is replaced by zeros (the
            middle of its min-max range) for the observation and the decoder alike. Off by default
            (the paper). With few demonstrations the policy can read where the arm is heading from
            qpos alone and never learn to look; this takes that shortcut away for part of the batch.
        lr, weight_decay, betas, warmup_steps: AdamW with linear warm-up then cosine decay.
        ema_power, ema_max: EMA schedule; ``use_ema: false`` disables it.
    """

    def __init__(
        self,
        decoder: DecoderFactory,
        observation: str = "mae_context",
        mae_ckpt: str | None = None,
        mvmae: dict | None = None,
        resnet: dict | None = None,
        freeze_mae: bool = False,
        context_cache: bool = False,
        mark_visible: bool = False,
        decoder_per_view: bool = False,
        phi_per_view: bool = False,
        phi_views: list[str] | None = None,
        chunk_t_views: str = "drawn",
        selector: SelectorFactory | None = None,
        objective: str = "straight_through",
        objective_args: dict | None = None,
        views: list[str] | None = None,
        cameras: list[str] | None = None,
        chunk_size: int = 100,
        image_size: int = 96,
        frame_size: int = 96,
        task: str | None = None,
        state_dim: int = 14,
        action_dim: int = 14,
        normalization: str = "minmax",
        lambda1: float = 2.0,
        lambda2: float = 1.0,
        stage_two_at: float = 0.5,
        temperature: float = 1.0,
        gumbel: bool = False,
        epsilon: float = 0.0,
        entropy_weight: float = 0.0,
        balance_weight: float = 0.0,
        state_dropout: float = 0.0,
        lr: float = 1e-4,
        weight_decay: float = 1e-6,
        betas: tuple[float, float] = (0.95, 0.999),
        warmup_steps: int = 500,
        use_ema: bool = True,
        ema_power: float = 0.75,
        ema_max: float = 0.9999,
        val_sample_batches: int = 1,
    ):
        super().__init__()
        self.save_hyperparameters()
        if not 0.0 <= state_dropout <= 1.0:
            raise ValueError(f"model.init_args.state_dropout must be in [0, 1]; got {state_dropout}")
        if not cameras:
            raise ValueError("model.init_args.cameras is empty: set data.cameras (linked into the model)")
        self.cameras = list(cameras)
        if selector is not None and views is not None:
            raise ValueError(
                "model.init_args.views must be null with a selector: MAE-Select chooses among all cameras"
            )
        if selector is None and views is None:
            views = list(cameras)
        if views is not None:
            unknown = [v for v in views if v not in self.cameras]
            if unknown:
                raise ValueError(f"model.init_args.views {unknown} are not among data.cameras {self.cameras}")
        self.views = views
        if chunk_t_views not in CHUNK_T_VIEWS:
            raise ValueError(
                f"model.init_args.chunk_t_views must be one of {', '.join(CHUNK_T_VIEWS)}; "
                f"got {chunk_t_views!r}"
            )
        if chunk_t_views != "drawn" and selector is None:
            raise ValueError(
                "model.init_args.chunk_t_views applies to a policy with a selector; a fixed-view baseline "
                f"sees its views {views} on every sample: leave it at 'drawn'"
            )
        if phi_views is not None:
            unknown = [v for v in phi_views if v not in self.cameras]
            if unknown or not phi_views:
                raise ValueError(
                    f"model.init_args.phi_views {list(phi_views)} must name some of data.cameras "
                    f"{self.cameras}"
                )
        # Which cameras' action losses reach phi: (V,) bool. Rebuilt from phi_views on loading.
        self.register_buffer(
            "_phi_cameras",
            torch.tensor([phi_views is None or c in phi_views for c in self.cameras]),
            persistent=False,
        )
        self.register_buffer(
            "view_ids", torch.tensor([self.cameras.index(v) for v in (views or [])], dtype=torch.long)
        )
        for option, on in (("decoder_per_view", decoder_per_view), ("phi_per_view", phi_per_view)):
            if on and views is not None and len(views) != 1:
                raise ValueError(
                    f"model.init_args.{option} needs one camera a sample (MAE-Select, or one fixed "
                    f"view); model.init_args.views is {views}"
                )
        self.observation = build_observation(
            observation,
            self.cameras,
            image_size,
            state_dim,
            mae_ckpt=mae_ckpt,
            mvmae=mvmae,
            resnet=resnet,
            freeze_mae=freeze_mae,
            context_cache=context_cache,
            mark_visible=mark_visible,
            per_view=phi_per_view,
        )
        heads = [
            decoder(self.observation.out_dim, state_dim, action_dim, chunk_size)
            for _ in (self.cameras if decoder_per_view else [None])
        ]
        self.decoder = PerViewDecoder(heads) if decoder_per_view else heads[0]
        self.selector = (
            selector(self.observation.out_dim, action_dim, chunk_size, len(self.cameras))
            if selector
            else None
        )
        # qpos is always min-max scaled, as in MV-MAE pretraining (its state embedding saw that scale);
        # ``normalization`` chooses the actions' scaling, which is what the decoders care about.
        self.normalizer = Normalizer(
            mode={"qpos": "minmax", "action": normalization}, dims={"qpos": state_dim, "action": action_dim}
        )
        self.objective = build_objective(objective, objective_args) if self.selector is not None else None
        if self.objective is not None and self.objective.needs_images and self.observation.frozen:
            raise ValueError(
                "model.init_args.freeze_mae: true with the pixel-space straight-through estimator would "
                "give the selector no gradient (no backward through a frozen MV-MAE): set "
                "model.init_args.objective_args: {space: context}, or use objective: counterfactual"
            )
        if phi_views is not None and self.objective is not None and self.objective.needs_images:
            if stage_two_at < 1.0:
                # Its signal to psi runs through phi's forward on y . O; a detached context would cut it.
                raise ValueError(
                    "model.init_args.phi_views cannot be combined with the pixel-space straight-through "
                    "estimator in stage two: set stage_two_at: 1.0, objective_args: {space: context}, or "
                    "objective: counterfactual"
                )
        self.explore = Exploration(temperature, gumbel, epsilon)
        # torchmetrics means aggregate over batches and DDP ranks alike; one per camera a policy can see.
        self.val_l1 = nn.ModuleDict({"all": MeanMetric()})
        if self.selector is not None:
            self.val_l1.update({cam: MeanMetric() for cam in self.cameras})
        self.register_buffer("stage", torch.tensor(1))
        if self.selector is not None:
            self.selector.requires_grad_(False)  # stage one: the selector is frozen
        self.ema = EMA(self.networks(), power=ema_power, max_decay=ema_max) if use_ema else None
        self._view_counts = torch.zeros(len(self.cameras), dtype=torch.long)

    # -- parts ------------------------------------------------------------------------------------
    def networks(self) -> nn.ModuleList:
        """The trained networks (observation encoder, decoder, selector) — what EMA averages."""
        return nn.ModuleList([m for m in (self.observation, self.decoder, self.selector) if m is not None])

    @property
    def selecting(self) -> bool:
        return self.selector is not None

    @property
    def method(self) -> str:
        """A short label of the configured method (for reports): e.g. ``mae_select/diffusion``."""
        obs = {"mae_context": "mae", "mae_encoder": "mae_encoder"}.get(self.hparams.observation, "resnet")
        obs += "_per_view" if self.hparams.phi_per_view else ""
        per_view = isinstance(self.decoder, PerViewDecoder)
        one = self.decoder.heads[0] if per_view else self.decoder
        dec = type(one).__name__.replace("Decoder", "").lower()
        dec += "_per_view" if per_view else ""
        views = "select" if self.selecting else "+".join(self.views)
        return f"{obs}/{dec}/{views}"

    def set_stage(self, stage: int) -> None:
        """Stage 1: imitation only, selector frozen. Stage 2: the selector trains as well."""
        self.stage.fill_(stage)
        if self.selector is not None:
            self.selector.requires_grad_(stage >= 2)

    # -- Lightning hooks ----------------------------------------------------------------------------
    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is None or not hasattr(dm, "spec"):
            return
        spec = dm.spec
        for key in ("state_dim", "action_dim", "chunk_size"):
            if spec.get(key) is not None and spec[key] != self.hparams[key]:
                data_dir = dm.hparams.get("data_dir", "?")
                raise ValueError(
                    f"model.init_args.{key} = {self.hparams[key]} but the data in {data_dir} "
                    f"has {key} = {spec[key]}"
                )
        if self.selecting and not dm.hparams.get("pairs", True):
            raise ValueError("MAE-Select trains on chunk pairs: set data.pairs: true")
        if self.hparams.context_cache and dm.hparams.get("crop_size") and dm.hparams.get("random_crop", True):
            raise ValueError(
                "model.init_args.context_cache keeps one context per frame, but data.random_crop is on "
                f"(crop_size {dm.hparams['crop_size']}): set data.init_args.random_crop: false"
            )
        if not bool(self.normalizer.fitted):
            self.normalizer.load_stats(dm.stats)
        self._train_seeds = _demo_seeds(dm)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # What a policy needs to be rebuilt anywhere: the MV-MAE's architecture (its weights are in
        # the state dict, so the pretraining file is not needed) and the demonstrations' seeds
        # (evaluation refuses to test on them).
        extra: dict = {"train_seeds": getattr(self, "_train_seeds", None), "spec": self.spec()}
        mae = getattr(self.observation, "mae", None)
        if mae is not None:
            extra["mvmae_config"] = dict(mae.config)
            extra["mae_cameras"] = list(self.observation.mae_cameras)
        checkpoint["maeselect"] = extra

    def spec(self) -> dict:
        """What a checkpoint of this module is a policy *for*: task, cameras, views, method, sizes.

        Saved in every checkpoint; loading one into a module with another spec is refused."""
        hp = self.hparams
        return {
            "task": hp.task,
            "cameras": list(self.cameras),
            "views": list(self.views) if self.views is not None else None,
            "observation": hp.observation,
            "phi_per_view": bool(hp.phi_per_view),
            "decoder": type(self.decoder).__name__,
            "selector": type(self.selector).__name__ if self.selector is not None else None,
            "chunk_size": int(hp.chunk_size),
            "image_size": int(hp.image_size),
            "state_dim": int(hp.state_dim),
            "action_dim": int(hp.action_dim),
        }

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        where = getattr(self._trainer, "ckpt_path", None) if self._trainer is not None else None
        where = f"checkpoint {where}" if where else "the checkpoint"
        saved = checkpoint.get("maeselect", {}).get("spec")
        if saved:
            # Refused here, before the weights load: Lightning's strict load would report only tensor
            # names and shapes, and a checkpoint of another task or camera set may even load silently.
            mine = self.spec()
            diff = [k for k in saved if k in mine and saved[k] != mine[k]]
            if diff:
                lines = "; ".join(f"{k}: checkpoint {saved[k]!r}, this run {mine[k]!r}" for k in diff)
                raise CheckpointError(
                    f"{where} is a policy of another configuration ({lines}); resume a run with the config "
                    "it was trained with, or start a new run (model.init_args.* / data.init_args.*)"
                )
        self._check_camera_order(checkpoint, where)
        fitted = checkpoint.get("state_dict", {}).get("normalizer.fitted")
        if fitted is not None and not bool(fitted):
            raise CheckpointError(
                f"{where} carries no normalisation statistics (normalizer.fitted is false): it was saved "
                "before the data module's stats were loaded and can neither act nor resume"
            )
        self._train_seeds = checkpoint.get("maeselect", {}).get("train_seeds")

    def _check_camera_order(self, checkpoint: dict, where: str) -> None:
        """Refuse a checkpoint whose MV-MAE camera order disagrees with this module's MV-MAE.

        Without a pretraining file (``mae_ckpt: null``, as a policy is rebuilt from its checkpoint)
        the checkpoint's saved order is the truth and is loaded with the weights.
        """
        mine = getattr(self.observation, "mae_ids", None)
        if mine is None:
            return
        state = checkpoint.get("state_dict", {})
        saved = state.get("observation.mae_ids")
        if saved is None:
            # Saved before the mapping was persisted: the order it trained with is unknown.
            warnings.warn(
                f"{where} does not record its MV-MAE camera order (saved by an older maeselect); "
                f"assuming this run's order {self.observation.mae_cameras}",
                stacklevel=2,
            )
            state["observation.mae_ids"] = mine.clone()
            return
        if self.hparams.mae_ckpt is not None and not torch.equal(saved.cpu(), mine.cpu()):
            theirs = checkpoint.get("maeselect", {}).get("mae_cameras")
            raise CheckpointError(
                f"{where} maps the cameras {self.cameras} onto MV-MAE views {saved.tolist()}"
                + (f" (MV-MAE order {theirs})" if theirs else "")
                + f", but the MV-MAE of model.init_args.mae_ckpt={self.hparams.mae_ckpt} has the order "
                f"{self.observation.mae_cameras} (views {mine.tolist()}): its view embeddings would "
                "be read for the wrong cameras; use the MV-MAE the policy was trained with"
            )

    def configure_callbacks(self):
        if not self.selecting:
            return []
        from maeselect.stage import SelectorStage

        return [SelectorStage(self.hparams.stage_two_at)]

    def configure_optimizers(self):
        params = [p for p in self.networks().parameters()]
        opt = torch.optim.AdamW(
            params,
            lr=self.hparams.lr,
            weight_decay=self.hparams.weight_decay,
            betas=tuple(self.hparams.betas),
        )
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warmup = min(self.hparams.warmup_steps, max(1, total // 10))

        def schedule(step: int) -> float:
            if step < warmup:
                return (step + 1) / warmup
            return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total - warmup))))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, schedule)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    def on_after_backward(self) -> None:
        # DDP synchronises only the parameters that require grad when it wraps the model, and the
        # selector is frozen then (stage one). In stage two its gradients would stay per-rank: the
        # selectors drift apart and, through gradient clipping's global norm, so does everything else.
        # Averaging them here (before clipping) is idempotent, so harmless if DDP did track them.
        if self.selector is None or self._trainer is None or self.trainer.world_size <= 1:
            return
        grads = [p.grad for p in self.selector.parameters() if p.grad is not None]
        if grads:
            flat = self.trainer.strategy.reduce(torch.cat([g.reshape(-1) for g in grads]), reduce_op="mean")
            for g, avg in zip(grads, torch.split(flat, [g.numel() for g in grads]), strict=True):
                g.copy_(avg.view_as(g))

    def on_train_batch_end(self, outputs, batch, batch_idx) -> None:
        if self.ema is not None:
            self.ema.update(self.networks())

    def on_train_epoch_start(self) -> None:
        self._view_counts.zero_()

    def on_train_epoch_end(self) -> None:
        total = int(self._view_counts.sum())
        if self.selecting and total:
            for cam, n in zip(self.cameras, self._view_counts.tolist(), strict=True):
                self.log(f"train/view_usage/{cam}", n / total, sync_dist=True)

    # -- Algorithm 1 ----------------------------------------------------------------------------------
    def _normalized(self, batch: ChunkBatch, prefix: str = ""):
        """qpos, actions, is_pad of chunk t (or ``next_``) normalised, and which samples' qpos was hidden
        (state dropout; (B,) bool)."""
        qpos = self.normalizer.normalize("qpos", batch[prefix + "qpos"].float())
        actions = self.normalizer.normalize("action", batch[prefix + "actions"].float())
        p = float(self.hparams.state_dropout)
        hidden = torch.zeros(qpos.shape[0], dtype=torch.bool, device=qpos.device)
        if self.training and p > 0:
            hidden = torch.rand(qpos.shape[0], device=qpos.device) < p
            qpos = qpos * ~hidden[:, None]
        return qpos, actions, batch[prefix + "is_pad"].bool(), hidden

    def _phi_sees(self, context: torch.Tensor, view: torch.Tensor) -> torch.Tensor:
        """``context`` (B, ...) with the samples whose camera ``view`` (B,) is not in ``phi_views``
        detached, so their action loss trains the decoder but not phi."""
        if self.hparams.phi_views is None:  # the paper: a Python test, no device sync per step
            return context
        keep = self._phi_cameras[view].view(-1, *[1] * (context.dim() - 1))
        return torch.where(keep, context, context.detach())

    def _frame_keys(self, batch: ChunkBatch, offset: int, hidden: torch.Tensor) -> torch.Tensor | None:
        """(B,) ids of the frames at ``t + offset``, qpos hidden or not: the context cache's keys
        (None without a cache)."""
        if getattr(self.observation, "cache", None) is None:
            return None
        t = batch["t"].long() + offset
        return (batch["episode"].long() * 2**32 + t) * 2 + hidden.long()

    def _one_view(
        self, raw: torch.Tensor, view: torch.Tensor, qpos: torch.Tensor, keys: torch.Tensor | None
    ) -> torch.Tensor:
        """Each sample's context (B, N, D) from its camera ``view`` (B,) of ``raw`` (B, V, 3, H, W)
        uint8, with qpos (B, S)."""
        arange = torch.arange(raw.shape[0], device=raw.device)
        seen = self.observation(to_float(raw[arange, view]).unsqueeze(1), view[:, None], qpos, keys=keys)
        return self._phi_sees(seen, view)

    def _every_view(self, raw: torch.Tensor, qpos: torch.Tensor, keys: torch.Tensor | None) -> torch.Tensor:
        """Each camera's context (B, V, N, D) of ``raw`` (B, V, 3, H, W) uint8 with qpos (B, S), in one
        encoder call: (B*V, 1, ...) camera-minor, back to (B, V, ...)."""
        b, v = raw.shape[:2]
        views = to_float(raw.reshape(b * v, 1, *raw.shape[2:]))
        ids = torch.arange(v, device=raw.device).repeat(b)
        keys_v = keys.repeat_interleave(v, 0) if keys is not None else None
        out = self.observation(views, ids[:, None], qpos.repeat_interleave(v, 0), keys=keys_v)
        out = self._phi_sees(out, ids)
        return out.reshape(b, v, *out.shape[1:])

    def _next_chunk(self, batch: ChunkBatch) -> NextChunk:
        """Chunk t+T for a selector objective, with the ways to see it (contexts cached when possible)."""
        qpos, actions, is_pad, hidden = self._normalized(batch, "next_")
        keys = self._frame_keys(batch, int(self.hparams.chunk_size), hidden)
        raw = batch["next_images"]  # (B, V, 3, H, W) uint8

        def encode(views: torch.Tensor, view: torch.Tensor) -> torch.Tensor:
            return self.observation(views, view[:, None], qpos)

        def context_of(view: torch.Tensor) -> torch.Tensor:
            return self._one_view(raw, view, qpos, keys)

        def contexts() -> torch.Tensor:
            return self._every_view(raw, qpos, keys)

        images = to_float(raw) if self.objective.needs_images else None
        return NextChunk(qpos, actions, is_pad, images, encode, contexts, context_of)

    def losses(self, batch: ChunkBatch) -> dict[str, torch.Tensor]:
        """All loss terms of one batch; ``total`` is L_total (Eq. 5) plus any selector-only terms."""
        raw = batch["images"]  # (B, V, 3, H, W) uint8
        qpos, actions, is_pad, hidden = self._normalized(batch)
        keys = self._frame_keys(batch, 0, hidden)
        out: dict[str, torch.Tensor] = {}
        b = raw.shape[0]
        arange = torch.arange(b, device=raw.device)
        if not self.selecting:
            out["action"], logs = self._fixed_view_loss(raw, qpos, actions, is_pad, keys)
            total = out["action"]
            if "next_images" in batch and self.hparams.lambda1:
                # Eq. 5 without a selector (data.pairs: true, a diagnostic): chunk t+T from the same
                # views, so a fixed-view policy trains on exactly the pairs MAE-Select trains on.
                n_qpos, n_actions, n_pad, n_hidden = self._normalized(batch, "next_")
                n_keys = self._frame_keys(batch, int(self.hparams.chunk_size), n_hidden)
                out["next_action"], _ = self._fixed_view_loss(
                    batch["next_images"], n_qpos, n_actions, n_pad, n_keys
                )
                total = total + self.hparams.lambda1 * out["next_action"]
        else:
            # Step 1: a uniformly drawn view v_t gives C_t and L_action(t).
            v_t = torch.randint(len(self.cameras), (b,), device=raw.device)
            if self.hparams.chunk_t_views == "all":
                # L_action(t) from every camera (not the paper's); the selector still reads v_t's C_t.
                every = self._every_view(raw, qpos, keys)
                context = every[arange, v_t]
                out["action"], logs = self._mean_over_views(every, qpos, actions, is_pad)
            else:
                context = self._one_view(raw, v_t, qpos, keys)
                out["action"], logs = self.decoder.loss(context, qpos, actions, is_pad, view=v_t)
            nxt = self._next_chunk(batch)
            choice = None
            if int(self.stage) >= 2:
                # Steps 2-3: the objective chooses the next view and says what trains psi.
                sel = self.objective(
                    self.selector, self.decoder, context, actions, nxt, self.explore, self.training
                )
                out["next_action"], choice = sel.next_action, sel.choice
                out.update({f"selector/{k}": v for k, v in sel.logs.items()})
                if sel.selector_loss is not None:
                    out["selector_loss"] = sel.selector_loss
                out.update(self._anti_collapse(context, actions))
            elif self.hparams.lambda1:
                # Stage one: a uniformly drawn next view, the selector frozen and unused.
                choice = torch.randint(len(self.cameras), (b,), device=raw.device)
                out["next_action"], _ = self.decoder.loss(
                    nxt.context_of(choice), nxt.qpos, nxt.actions, nxt.is_pad, view=choice
                )
            total = out["action"] + self.hparams.lambda1 * out.get("next_action", 0.0)
            if "selector_loss" in out:  # trains psi only (its input is detached)
                total = total + out["selector_loss"]
            if "usage_entropy" in out:  # maximise batch-level view entropy against collapse
                total = total - self.hparams.entropy_weight * out["usage_entropy"]
            if "load_balance" in out:
                total = total + self.hparams.balance_weight * out["load_balance"]
            # (Stage one with lambda1 = 0 leaves chunk t+T out: it has no weight in L_total.)
            if choice is not None:
                out["choice"] = choice.detach()
        if self.hparams.lambda2:
            mae = self.observation.mae_loss(to_float(raw), qpos)
            if mae is not None:
                out["mae"] = mae
                total = total + self.hparams.lambda2 * mae
        out["total"] = total
        out.update({f"decoder/{k}": v for k, v in logs.items()})
        return out

    def _fixed_view_loss(
        self,
        raw: torch.Tensor,
        qpos: torch.Tensor,
        actions: torch.Tensor,
        is_pad: torch.Tensor,
        keys: torch.Tensor | None,
    ) -> tuple[torch.Tensor, dict]:
        """L_action of a fixed-view baseline on one chunk, and the decoder's logs.

        raw: (B, V, 3, H, W) uint8, every camera (the baseline's ``views`` are taken from it);
        qpos (B, S), actions (B, T, A), is_pad (B, T) normalised; keys: (B,) context-cache ids or None.
        """
        ids = self.view_ids.expand(raw.shape[0], -1)
        context = self.observation(to_float(raw[:, self.view_ids]), ids, qpos, keys=keys)
        return self.decoder.loss(context, qpos, actions, is_pad, view=seen_camera(ids))

    def _mean_over_views(
        self, every: torch.Tensor, qpos: torch.Tensor, actions: torch.Tensor, is_pad: torch.Tensor
    ) -> tuple[torch.Tensor, dict]:
        """L_action of one chunk averaged over cameras, and the decoder's logs averaged likewise.

        every: (B, V, N, D) each camera's context; qpos (B, S), actions (B, T, A), is_pad (B, T)
        normalised.
        """
        b, v = every.shape[:2]
        losses, logs = [], {}
        for view in range(v):
            seen = torch.full((b,), view, dtype=torch.long, device=every.device)
            loss, one = self.decoder.loss(every[:, view], qpos, actions, is_pad, view=seen)
            losses.append(loss)
            for k, x in one.items():
                logs[k] = logs.get(k, 0.0) + x / v
        return torch.stack(losses).mean(), logs

    def _anti_collapse(self, context: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor]:
        """The usage-entropy and load-balance terms, from a selector pass on a detached C_t (psi only)."""
        hp = self.hparams
        if not (hp.entropy_weight or hp.balance_weight):
            return {}
        _, probs, choice = self.explore.choose(self.selector(context.detach(), actions), self.training)
        out = {}
        if hp.entropy_weight:
            out["usage_entropy"] = usage_entropy(probs)
        if hp.balance_weight:
            out["load_balance"] = load_balance(probs, choice)
        return out

    def training_step(self, batch: ChunkBatch, batch_idx: int) -> torch.Tensor:
        out = self.losses(batch)
        if "choice" in out and int(self.stage) >= 2:
            self._view_counts += torch.bincount(out["choice"].cpu(), minlength=len(self.cameras))
        bs = batch["images"].shape[0]
        for k, v in out.items():
            if k != "choice":
                self.log(
                    f"train/{k}" if k != "total" else "train/loss", v, batch_size=bs, prog_bar=k == "total"
                )
        self.log("train/stage", self.stage.float(), batch_size=bs)
        return out["total"]

    def validation_step(self, batch: ChunkBatch, batch_idx: int) -> None:
        bs = batch["images"].shape[0]
        with self.ema_weights():
            out = self.losses(batch)
            for k, v in out.items():
                if k != "choice":
                    self.log(f"val/{k}" if k != "total" else "val/loss", v, batch_size=bs, sync_dist=True)
            if batch_idx < self.hparams.val_sample_batches:
                # Loss does not predict success; the sampled chunk's error is a closer proxy. A policy
                # that chooses its camera is measured on each camera it can be given.
                keep = ~batch["is_pad"].bool()
                for cam in self.cameras if self.selecting else [None]:
                    view = None if cam is None else self.cameras.index(cam)
                    err = (self.predict_chunk(batch, view=view) - batch["actions"].float()).abs()[keep]
                    self.val_l1["all"].update(err)
                    if cam is not None:
                        self.val_l1[cam].update(err)
                        self.log(f"val/action_l1/{cam}", self.val_l1[cam], batch_size=bs)
                self.log("val/action_l1", self.val_l1["all"], batch_size=bs)

    # -- inference ------------------------------------------------------------------------------------
    def ema_weights(self):
        """Context manager: evaluate with EMA weights (a no-op without EMA)."""
        if self.ema is None:
            import contextlib

            return contextlib.nullcontext()
        return self.ema.average_parameters(self.networks())

    @torch.no_grad()
    def predict_chunk(
        self, batch: ChunkBatch, generator: torch.Generator | None = None, view: int | None = None
    ) -> torch.Tensor:
        """Sample an action chunk (B, T, A) in physical units for chunk t of ``batch``.

        Fixed-view methods see their views; MAE-Select sees camera ``view`` (index; default 0).
        """
        images = to_float(batch["images"])
        b = images.shape[0]
        ids = (
            self.view_ids.expand(b, -1)
            if not self.selecting
            else torch.full((b, 1), view or 0, dtype=torch.long, device=images.device)
        )
        views = images[torch.arange(b, device=images.device)[:, None], ids]
        qpos = self.normalizer.normalize("qpos", batch["qpos"].float())
        actions, _ = self.act(views, ids, qpos, generator)
        return actions

    @torch.no_grad()
    def act(
        self,
        views: torch.Tensor,
        view_ids: torch.Tensor,
        qpos: torch.Tensor,
        generator: torch.Generator | None = None,
        choose: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One chunk of closed-loop control.

        Args:
            views: (B, n, 3, H, W) float in [0, 1]; view_ids: (B, n); qpos: (B, S) normalised.
            choose: MAE-Select only: ``choose(context (B, N, D), chunk (B, T, A) normalised,
                logits (B, V)) -> (B,)`` view indices, in place of the selector's argmax (e.g.
                sampling, when psi learns from closed-loop episodes).
        Returns:
            actions (B, T, A) in physical units, and for MAE-Select the next view index (B,) chosen
            from the context and the predicted chunk (ground truth is not available at run time).
        """
        context = self.observation(views, view_ids, qpos)
        chunk = self.decoder.sample(context, qpos, generator=generator, view=seen_camera(view_ids))
        next_view = None
        if self.selecting:
            logits = self.selector(context, chunk)
            next_view = logits.argmax(-1) if choose is None else choose(context, chunk, logits)
        return self.normalizer.unnormalize("action", chunk), next_view
