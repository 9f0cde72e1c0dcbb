"""One observation encoder (phi) per camera: phi^v, chosen by the camera each sample was seen from.

MAE-Select needs one policy that acts from whichever camera the selector picked. A decoder per
camera (:class:`~maeselect.models.decoders.per_view.PerViewDecoder`) removed what sharing the
decoder cost; sharing phi still cost the best camera its grasp and lift: on
``box_in_bin_disturbance`` the one policy given ``left`` lifted the box in 2% of episodes, and in
60% once only ``left``'s action losses fine-tuned phi (``phi_views: [left]``, BENCHMARKS.md,
issue 18). That diagnosis fixes a camera in advance. ``PerViewObservation`` removes the sharing
for every camera at once: each camera gets its own copy of the pretrained MV-MAE, fine-tuned by
its own samples' action losses. It is the full-rank upper bound of any per-camera adapter on a
shared phi: if copies do not help, a low-rank adapter will not either.

It is an option of the policy module (``phi_per_view: true``). Every copy starts from the same
pretrained weights. It also copies a ResNet (``observation: resnet``): with a decoder per camera,
that is one Diffusion Policy per camera under one selector (DP-Select, ``configs/<task>_dp_select.yaml``;
not the paper's method). On ``box_in_bin_screen`` two such one-camera policies, handed over at the
grasp by a fixed rule, beat both fixed cameras (BENCHMARKS.md, issue 18); DP-Select asks whether a
trained selector finds that hand-over. The compute per sample stays that of one encoder; parameters
and optimiser state grow V-fold.

L_MAE: copy v reconstructs every view of every V-th sample of the batch (rows v, v + V, ...), so
the reconstruction costs what one MV-MAE's does, and the returned loss is the sum of the copies'
means: each copy is held to its pretraining objective with the weight lambda2, as the one phi of
the paper is. Its logged value is therefore about V times that of one MV-MAE.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from maeselect.models.observation_encoder import ObservationEncoder, TokenLayout
from maeselect.models.routing import camera_groups, in_batch_order


class PerViewObservation(ObservationEncoder):
    """``copies[v]`` turns the views seen from camera v into C_t (B, N, D).

    Args:
        base: the observation encoder to copy, once per camera, in the policy's camera order: the
            MV-MAE context (:class:`~maeselect.models.observation.MAEContext`) or the ResNet.
        cameras: the policy's cameras (V >= 1).
    """

    def __init__(self, base: ObservationEncoder, cameras: list[str]):
        super().__init__()
        if base.frozen:
            raise ValueError(
                "model.init_args.phi_per_view with freeze_mae: true would hold V identical fixed copies of "
                "phi (one phi): set freeze_mae: false"
            )
        self.copies = nn.ModuleList([base] + [copy.deepcopy(base) for _ in cameras[1:]])
        self.out_dim = base.out_dim
        if hasattr(base, "mae_ids"):
            self.mae_cameras = list(base.mae_cameras)
            # The camera order of every copy, kept where the policy's checkpoint checks look for it.
            self.register_buffer("mae_ids", base.mae_ids.clone())

    @property
    def mae(self) -> nn.Module:
        """Copy 0's MV-MAE: what the checkpoint records as the MV-MAE's architecture (an
        AttributeError for ResNet copies, which have none)."""
        mae = getattr(self.copies[0], "mae", None)
        if mae is None:
            raise AttributeError("PerViewObservation of ResNet copies has no MV-MAE")
        return mae

    def forward(
        self,
        views: torch.Tensor,
        view_ids: torch.Tensor,
        qpos: torch.Tensor,
        keys: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``views`` (B, 1, 3, H, W) with ``view_ids`` (B, 1): each sample through its camera's copy."""
        if view_ids.dim() != 2 or view_ids.shape[1] != 1:
            raise ValueError(
                "model.init_args.phi_per_view needs one camera a sample (MAE-Select, or one fixed view); "
                f"got view_ids of shape {tuple(view_ids.shape)}"
            )
        b = views.shape[0]
        groups = camera_groups(view_ids[:, 0], b, len(self.copies), "PerViewObservation")
        if len(groups) == 1:
            return self.copies[groups[0][0]](views, view_ids, qpos)
        return in_batch_order(
            [(rows, self.copies[v](views[rows], view_ids[rows], qpos[rows])) for v, rows in groups], b
        )

    def token_layout(self, fixed_views: list[int] | None) -> TokenLayout:
        """Every copy's layout is copy 0's (they are copies)."""
        return self.copies[0].token_layout(fixed_views)

    def mae_loss(self, images: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor | None:
        """Sum over copies of L_MAE (Eq. 1), copy v on rows v, v + V, ... of ``images`` (B, V', 3, H, W)."""
        n = len(self.copies)
        losses = [
            self.copies[v].mae_loss(images[v::n], qpos[v::n]) for v in range(n) if images[v::n].shape[0]
        ]
        if not losses or any(loss is None for loss in losses):
            return None
        return torch.stack(losses).sum()
