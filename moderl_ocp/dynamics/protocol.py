"""What the math modules (:mod:`.elbo`, :mod:`.predictions`) need of a mixture of SVGP
experts: a structural type, so that they never import the model that uses them."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import gpflow
import numpy as np

__all__ = ["MixtureLike"]


class MixtureLike(Protocol):
    """A mixture of K SVGP experts with an SVGP gating network
    (:class:`~moderl_ocp.dynamics.model.MixtureOfSVGPExperts` is one)."""

    @property
    def experts(self) -> Sequence[gpflow.models.SVGP]:
        """The K experts, each with P = Ds latent GPs on ŝ = (s, a)."""

    @property
    def gating(self) -> gpflow.models.SVGP:
        """The gating network on s, with G latent GPs."""

    @property
    def num_experts(self) -> int:
        """K."""

    @property
    def num_gating_functions(self) -> int:
        """G: 1 for K = 2 (probit), K otherwise (softmax)."""

    @property
    def state_dim(self) -> int:
        """Ds."""

    @property
    def action_dim(self) -> int:
        """Du."""

    @property
    def input_dim(self) -> int:
        """D = Ds + Du."""

    @property
    def noise_variances(self) -> np.ndarray:
        """(K, P) the experts' Gaussian noise variances."""
