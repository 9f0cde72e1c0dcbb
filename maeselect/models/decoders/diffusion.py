"""The diffusion action decoder pi_theta (paper Sec. 3.3, Algorithm 1 lines 6-7 and 15-16).

Training: a diffusion step ``k ~ U{0..K-1}`` and noise ``eps ~ N(0, I)`` are drawn per sample, the
chunk is noised by DDPM's forward process, and the denoiser predicts ``eps``:
``L_action = || eps - pi_theta(C_t, a^k, k) ||^2`` over the non-padded steps. Inference: DDIM from
pure noise in ``num_inference_steps`` steps (deterministic, eta = 0).

``prediction_type: sample`` swaps the target for the clean chunk itself,
``|| a^0 - pi_theta(C_t, a^k, k) ||^2`` (the same schedulers, told to read the output as ``a^0``): an
option for small training budgets, where regressing the chunk directly may be learned sooner. The
paper (and Diffusion Policy) predict ``eps``, the default.
"""

from __future__ import annotations

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn

from maeselect.models.decoders.base import ActionDecoder, masked_mean, randn, sinusoidal
from maeselect.models.decoders.memory import MemoryEmbedding, context_memory

PREDICTION_TYPES = ("epsilon", "sample")


class TransformerDenoiser(nn.Module):
    """The denoiser (predicts ``eps`` or the clean chunk, per ``prediction_type``): action tokens
    self-attend and cross-attend to the condition tokens.

    The condition (memory) is ``[k token, qpos token, context tokens]``; each kind has a learned type
    embedding, and the context tokens are built by :func:`~maeselect.models.decoders.memory.context_memory`
    (with ``memory_embedding``, also each token's view, position and observed/estimated embedding;
    without it they carry only what the encoder gave them, so ``N`` can be anything).
    The step embedding is also added to every action token, so that each self-attention layer sees the
    noise level directly and not only through cross-attention.

    Shapes: ``noisy`` (B, T, A), ``k`` (B,) long, ``cond`` (B, 1 + N, d) from :meth:`condition` -> (B, T, A).
    """

    def __init__(
        self,
        context_dim: int,
        state_dim: int,
        action_dim: int,
        chunk_size: int,
        d_model: int,
        depth: int,
        heads: int,
        ffn_dim: int,
        dropout: float,
    ):
        super().__init__()
        if d_model % heads or d_model % 2:
            raise ValueError(f"d_model ({d_model}) must be even and divisible by heads ({heads})")
        self.d_model = d_model
        self.action_in = nn.Linear(action_dim, d_model)
        self.action_pos = nn.Parameter(torch.randn(1, chunk_size, d_model) * 0.02)
        self.step_mlp = nn.Sequential(
            nn.Linear(d_model, 4 * d_model), nn.Mish(), nn.Linear(4 * d_model, d_model)
        )
        self.qpos_in = nn.Linear(state_dim, d_model)
        self.context_in = nn.Linear(context_dim, d_model)
        # 0 = diffusion step, 1 = qpos, 2 = context.
        self.memory_type = nn.Embedding(3, d_model)
        nn.init.normal_(self.memory_type.weight, std=0.02)
        # Context widths and scales differ by encoder (MV-MAE hidden states vs ResNet features).
        self.memory_norm = nn.LayerNorm(d_model)
        layer = nn.TransformerDecoderLayer(
            d_model, heads, ffn_dim, dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.blocks = nn.TransformerDecoder(layer, depth)
        self.out_norm = nn.LayerNorm(d_model)
        self.head = nn.Linear(d_model, action_dim)

    def condition(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        embed: MemoryEmbedding | None = None,
        view: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The step-independent part of the memory: (B, 1 + N, d), computed once per sampled chunk."""
        qpos_tok = self.qpos_in(qpos)[:, None] + self.memory_type.weight[1]
        ctx = context_memory(self.context_in, self.memory_type.weight[2], context, embed, view)
        return torch.cat([qpos_tok, ctx], dim=1)

    def forward(self, noisy: torch.Tensor, k: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        step = self.step_mlp(sinusoidal(k, self.d_model).to(noisy.dtype))  # (B, d)
        memory = self.memory_norm(torch.cat([(step + self.memory_type.weight[0])[:, None], cond], dim=1))
        x = self.action_in(noisy) + self.action_pos + step[:, None]
        return self.head(self.out_norm(self.blocks(x, memory)))


class DiffusionDecoder(ActionDecoder):
    """Conditional DDPM over the action chunk with a transformer denoiser that cross-attends to C_t.

    **Why a transformer and not Diffusion Policy's 1D U-Net.** The U-Net is conditioned by FiLM on one
    vector, so C_t (2 x 196 MV-MAE tokens at paper scale) would first have to be pooled into a single
    vector; the MV-MAE's value is exactly its per-patch, per-view estimate of the scene, which pooling
    throws away. Cross-attention reads every context token, works for any ``N`` (392 MV-MAE tokens or
    1 ResNet token a view) without a pooling design per encoder, and is the same conditioning the ACT
    decoder uses, so Table 2's decoder swap changes only the generative model. It is also far smaller
    than the U-Net at image-config widths (down_dims 512-2048, roughly 250M parameters): defaults here follow
    Diffusion Policy's transformer variant (width 256, 8 layers, 4 heads).

    **Padding.** Padded steps are excluded from the loss. Their content is also replaced, before
    noising, by the last non-padded action: self-attention would otherwise let whatever sits there
    leak into the prediction of valid steps. This is what the batch contract already stores (rows
    past the end repeat the last action), so training and inference both see a full-length chunk.

    Actions must be normalised to [-1, 1] (``minmax``): the schedulers clip predicted samples there.

    Args:
        context_dim, state_dim, action_dim, chunk_size: see :class:`ActionDecoder`.
        hidden_dim: denoiser width.
        layers: number of denoiser blocks (self-attention, cross-attention, MLP).
        heads: attention heads.
        ffn_dim: MLP hidden width (default ``4 * hidden_dim``).
        dropout: dropout inside the blocks.
        num_train_steps: K, DDPM training steps (100).
        num_inference_steps: DDIM steps at sampling (10).
        beta_schedule: DDPM noise schedule (``squaredcos_cap_v2``).
        clip_sample: clip predicted clean chunks to [-1, 1].
        prediction_type: what the denoiser predicts, ``epsilon`` (the noise, the paper's) or
            ``sample`` (the clean chunk).
        memory_embedding: add to every context token of the memory its view, its position within
            that view's patch grid and whether the view was observed or estimated
            (:mod:`~maeselect.models.decoders.memory`; off by default: the memory is a set).
    """

    def __init__(
        self,
        context_dim: int,
        state_dim: int,
        action_dim: int,
        chunk_size: int,
        hidden_dim: int = 256,
        layers: int = 8,
        heads: int = 4,
        ffn_dim: int | None = None,
        dropout: float = 0.1,
        num_train_steps: int = 100,
        num_inference_steps: int = 10,
        beta_schedule: str = "squaredcos_cap_v2",
        clip_sample: bool = True,
        prediction_type: str = "epsilon",
        memory_embedding: bool = False,
    ):
        super().__init__(context_dim, state_dim, action_dim, chunk_size)
        self.memory_embedding = bool(memory_embedding)
        self.memory_width = hidden_dim
        if prediction_type not in PREDICTION_TYPES:
            raise ValueError(
                f"prediction_type must be one of {', '.join(PREDICTION_TYPES)}; got {prediction_type!r}"
            )
        self.prediction_type = prediction_type
        if not 1 <= num_inference_steps <= num_train_steps:
            raise ValueError(
                f"num_inference_steps must be in [1, num_train_steps={num_train_steps}]; "
                f"got {num_inference_steps}"
            )
        self.num_train_steps = num_train_steps
        self.num_inference_steps = num_inference_steps
        self.denoiser = TransformerDenoiser(
            context_dim, state_dim, action_dim, chunk_size, hidden_dim, layers, heads,
            ffn_dim or 4 * hidden_dim, dropout,
        )
        schedule = dict(
            num_train_timesteps=num_train_steps,
            beta_schedule=beta_schedule,
            clip_sample=clip_sample,
            prediction_type=prediction_type,
        )
        self.train_scheduler = DDPMScheduler(**schedule)
        self.sample_scheduler = DDIMScheduler(**schedule, set_alpha_to_one=True, steps_offset=0)

    def loss(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        actions: torch.Tensor,
        is_pad: torch.Tensor,
        generator: torch.Generator | None = None,
        reduction: str = "mean",
        view: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """MSE to the noise (or, with ``prediction_type: sample``, to the clean chunk) on the non-padded
        steps; see :meth:`ActionDecoder.loss`."""
        self.check_inputs(context, qpos, actions, is_pad)
        self.check_memory()
        b = actions.shape[0]
        clean = fill_padding(actions, is_pad)
        noise = randn(tuple(clean.shape), like=clean, generator=generator)
        device = generator.device if generator is not None else clean.device
        k = torch.randint(0, self.num_train_steps, (b,), generator=generator, device=device).to(clean.device)
        noisy = self.train_scheduler.add_noise(clean, noise, k)
        pred = self.denoiser(noisy, k, self.denoiser.condition(context, qpos, self.memory_embed, view))
        target = noise if self.prediction_type == "epsilon" else clean
        loss = masked_mean(((pred - target) ** 2).mean(-1), is_pad, reduction)
        return loss, {"mse": loss.detach().mean()}

    @torch.no_grad()
    def sample(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        generator: torch.Generator | None = None,
        view: torch.Tensor | None = None,
        num_inference_steps: int | None = None,
    ) -> torch.Tensor:
        """DDIM sampling (eta = 0) from Gaussian noise drawn with ``generator``: (B, T, A) in [-1, 1].

        ``num_inference_steps`` overrides the configured number of DDIM steps for this call.
        """
        self.check_inputs(context, qpos)
        self.check_memory()
        b = context.shape[0]
        cond = self.denoiser.condition(context, qpos, self.memory_embed, view)
        x = randn((b, self.chunk_size, self.action_dim), like=cond, generator=generator)
        scheduler = self.sample_scheduler
        scheduler.set_timesteps(num_inference_steps or self.num_inference_steps)
        for k in scheduler.timesteps:
            out = self.denoiser(x, k.to(x.device).expand(b), cond)  # eps or a^0, as trained
            x = scheduler.step(out, int(k), x).prev_sample
        return x


def fill_padding(actions: torch.Tensor, is_pad: torch.Tensor) -> torch.Tensor:
    """``actions`` (B, T, A) with each padded step replaced by the latest non-padded step before it."""
    steps = torch.arange(actions.shape[1], device=actions.device).expand_as(is_pad)
    source = torch.cummax(torch.where(is_pad, torch.zeros_like(steps), steps), dim=1).values
    return actions.gather(1, source[..., None].expand_as(actions))
