"""Model: point encoders (VN-DGCNN and the DGCNN ablation) and their Vector Neuron layers.

See :mod:`assemlm.model.encoders` for the encoder outputs (``F (B, f, 3)``, ``G (B, f, f)``,
the correlation ``C = G_fixed @ F_moving``) and :mod:`assemlm.model.vn` for the layers.
"""

from assemlm.model import encoders
from assemlm.model.encoders import *  # noqa: F403  (the names of encoders.__all__)

__all__ = list(encoders.__all__)
