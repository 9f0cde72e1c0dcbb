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

import contextlib
import math
from collections.abc import Callable

import lightning as L
import torch
from torch import nn
from torchmetrics import MeanMetric

from maeselect.checkpoints import check_policy_checkpoint, demo_seeds, policy_record, policy_spec
from maeselect.contract import ChunkBatch
from maeselect.metrics import PolicyMetrics
from maeselect.models.decoders.base import ActionDecoder
from maeselect.models.decoders.per_view import PerViewDecoder
from maeselect.models.ema import EMA
from maeselect.models.objectives import Exploration, NextChunk, build_objective, check_objective_fits
from maeselect.models.objectives.base import anti_collapse
from maeselect.models.observation import build_observation
from maeselect.models.routing import (
    every_view,
    fixed_views,
    frame_keys,
    mean_over_views,
    one_view,
    resolve_views,
    seen_camera,
    to_float,
)
from maeselect.models.selector import ViewSelector, average_gradients
from maeselect.normalize import Normalizer
from maeselect.stage import SelectorStage

__all__ = ["PolicyModule", "seen_camera", "to_float"]  # the two helpers: imported from here by bench/

DecoderFactory = Callable[[int, int, int, int], ActionDecoder]
"""(context_dim, state_dim, action_dim, chunk_size) -> action decoder."""
SelectorFactory = Callable[[int, int, int, int], ViewSelector]
"""(context_dim, action_dim, chunk_size, num_views) -> viewpoint selector."""


class PolicyModule(L.LightningModule):
    """Trains an action decoder (and, for MAE-Select, a viewpoint selector) on chunk batches.

    Args:
        decoder: the action decoder (class_path + options, e.g. ``memory_embedding``: see its docstring).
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
        phi_per_view: one copy of the observation encoder (the pretrained MV-MAE, or the ResNet) per
            camera, each trained by its own camera's samples (off by default: the paper shares phi);
            see :class:`~maeselect.models.per_view_observation.PerViewObservation`.
        phi_views: the cameras whose samples' action losses train phi; another camera's samples reach
            the decoder through a detached context (a diagnostic; null, the paper: every camera).
        chunk_t_views: which cameras' L_action(t) trains theta and phi with a selector: ``drawn``
            (Algorithm 1: the view v_t drawn for the sample) or ``all`` (the mean over every camera,
            not the paper's; C_t for the selector is still v_t's). See docs/training-and-configs.md.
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
            middle of its min-max range) for the observation and the decoder alike (off: the paper);
            it takes away the shortcut of reading the arm's course from qpos alone.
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
        self.cameras = list(cameras or [])
        # The cameras each sample is seen from, checked against each other (model.init_args.* errors).
        self.views = resolve_views(
            self.cameras, views, selector is not None, phi_views, chunk_t_views,
            {"decoder_per_view": decoder_per_view, "phi_per_view": phi_per_view},
        )
        # Which cameras' action losses reach phi: (V,) bool, rebuilt from phi_views on loading; None
        # (the paper, every camera) spares a test per step.
        phi_cameras = None if phi_views is None else torch.tensor([c in phi_views for c in self.cameras])
        self.register_buffer("_phi_cameras", phi_cameras, persistent=False)
        self.register_buffer(
            "view_ids", torch.tensor([self.cameras.index(v) for v in (self.views or [])], dtype=torch.long)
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
        if any(head.memory_embedding for head in heads):  # where each token of C_t comes from
            fixed = None if selector else self.view_ids.tolist()
            self.decoder.set_token_layout(self.observation.token_layout(fixed))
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
        if self.objective is not None:
            check_objective_fits(self.objective, self.observation.frozen, phi_views, stage_two_at)
        self.explore = Exploration(temperature, gumbel, epsilon)
        # torchmetrics means aggregate over batches and DDP ranks alike; one per camera a policy can see.
        self.val_l1 = nn.ModuleDict({"all": MeanMetric()})
        if self.selector is not None:
            self.val_l1.update({cam: MeanMetric() for cam in self.cameras})
        self.register_buffer("stage", torch.tensor(1))
        if self.selector is not None:
            self.selector.requires_grad_(False)  # stage one: the selector is frozen
        self.ema = EMA(self.networks(), power=ema_power, max_decay=ema_max) if use_ema else None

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
        self._train_seeds = demo_seeds(getattr(dm, "hparams", {}).get("data_dir"))

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # What a policy needs to be rebuilt anywhere, and what it is a policy for.
        checkpoint["maeselect"] = policy_record(self, getattr(self, "_train_seeds", None))

    def spec(self) -> dict:
        """What a checkpoint of this module is a policy *for* (:func:`~maeselect.checkpoints.policy_spec`)."""
        return policy_spec(self)

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        where = getattr(self._trainer, "ckpt_path", None) if self._trainer is not None else None
        check_policy_checkpoint(checkpoint, self, f"checkpoint {where}" if where else "the checkpoint")
        self._train_seeds = checkpoint.get("maeselect", {}).get("train_seeds")

    def configure_callbacks(self):
        # Attached here, so every trainer that fits a policy logs alike without a line in the configs.
        return [PolicyMetrics()] + ([SelectorStage(self.hparams.stage_two_at)] if self.selecting else [])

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
        if self.selector is not None and self._trainer is not None and self.trainer.world_size > 1:
            reduce = self.trainer.strategy.reduce
            average_gradients(self.selector, lambda flat: reduce(flat, reduce_op="mean"))

    def on_train_batch_end(self, outputs, batch, batch_idx) -> None:
        if self.ema is not None:
            self.ema.update(self.networks())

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

    def _frame_keys(self, batch: ChunkBatch, offset: int, hidden: torch.Tensor) -> torch.Tensor | None:
        """(B,) ids of the frames at ``t + offset``: the context cache's keys (None without a cache)."""
        if getattr(self.observation, "cache", None) is None:
            return None
        return frame_keys(batch["episode"], batch["t"].long() + offset, hidden)

    def _next_chunk(self, batch: ChunkBatch) -> NextChunk:
        """Chunk t+T for a selector objective, with the ways to see it (contexts cached when possible)."""
        qpos, actions, is_pad, hidden = self._normalized(batch, "next_")
        keys = self._frame_keys(batch, int(self.hparams.chunk_size), hidden)
        return NextChunk.seen_by(
            self.observation, batch["next_images"], qpos, actions, is_pad, keys,
            self._phi_cameras, with_images=self.objective.needs_images,
        )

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
                every = every_view(self.observation, raw, qpos, keys, self._phi_cameras)
                context = every[arange, v_t]
                out["action"], logs = mean_over_views(self.decoder, every, qpos, actions, is_pad)
            else:
                context = one_view(self.observation, raw, v_t, qpos, keys, self._phi_cameras)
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
                hp = self.hparams
                out.update(anti_collapse(self.selector, self.explore, context, actions, hp, self.training))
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
        self, raw: torch.Tensor, qpos: torch.Tensor, actions: torch.Tensor, is_pad: torch.Tensor, keys
    ) -> tuple[torch.Tensor, dict]:
        """L_action of a fixed-view baseline on one chunk of ``raw`` (B, V, 3, H, W) uint8, and the logs."""
        context, view = fixed_views(self.observation, raw, self.view_ids, qpos, keys)
        return self.decoder.loss(context, qpos, actions, is_pad, view=view)

    def training_step(self, batch: ChunkBatch, batch_idx: int) -> dict:
        out = self.losses(batch)
        # The terms travel to PolicyMetrics (detached by Lightning); "loss" is what it minimises.
        return {"loss": out["total"], "terms": out}

    def validation_step(self, batch: ChunkBatch, batch_idx: int) -> dict[str, torch.Tensor]:
        with self.ema_weights():
            return self.losses(batch)  # logged by PolicyMetrics, with the sampled chunks' error

    # -- inference ------------------------------------------------------------------------------------
    def ema_weights(self):
        """Context manager: evaluate with EMA weights (a no-op without EMA)."""
        return contextlib.nullcontext() if self.ema is None else self.ema.average_parameters(self.networks())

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
