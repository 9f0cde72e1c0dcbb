"""Action decoders pi_theta behind one interface (:class:`~maeselect.models.decoders.base.ActionDecoder`).

- :class:`DiffusionDecoder`: DDPM/DDIM over the chunk with a cross-attention transformer denoiser
  (Diffusion Policy, MAE-Diffusion, MAE-Select; Table 1).
- :class:`ACTDecoder`: ACT's CVAE transformer (ACT, MAE-ACT, MAE-Select with ACT; Table 2).

``DECODERS`` maps the short names used in configs to the classes.
"""

from maeselect.models.decoders.act import ACTDecoder
from maeselect.models.decoders.base import ActionDecoder
from maeselect.models.decoders.diffusion import DiffusionDecoder

DECODERS: dict[str, type[ActionDecoder]] = {"diffusion": DiffusionDecoder, "act": ACTDecoder}

__all__ = ["ACTDecoder", "ActionDecoder", "DECODERS", "DiffusionDecoder"]
