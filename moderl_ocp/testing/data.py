"""A synthetic two-mode regression data set with a known boundary (tests and experiments)."""

from __future__ import annotations

import numpy as np

from moderl_ocp.envs.transitions import Transitions

#: Noise variances of Δs in mode 0 and mode 1.
SYNTHETIC_NOISE = (1e-3, 2.5e-2)
#: Mode 1 holds for s > SYNTHETIC_BOUNDARY.
SYNTHETIC_BOUNDARY = 0.5


def synthetic_two_mode(n: int, seed: int) -> Transitions:
    """n transitions with a 1-D state s ~ U[−3, 3] and a 1-D action a ~ U[−1, 1].

    Mode 0 (s ≤ 0.5): Δs = 0.5 sin(1.5 s) + 0.3 a, noise variance 1e-3;
    mode 1 (s > 0.5): Δs = −0.6 + 0.2 s − 0.3 a, noise variance 2.5e-2.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1; got {n!r}")
    rng = np.random.default_rng(seed)
    s = rng.uniform(-3.0, 3.0, size=(n, 1))
    a = rng.uniform(-1.0, 1.0, size=(n, 1))
    mode = (s[:, 0] > SYNTHETIC_BOUNDARY).astype(int)
    f0 = 0.5 * np.sin(1.5 * s[:, 0]) + 0.3 * a[:, 0]
    f1 = -0.6 + 0.2 * s[:, 0] - 0.3 * a[:, 0]
    noise_std = np.sqrt(np.where(mode == 0, *SYNTHETIC_NOISE))
    delta = np.where(mode == 0, f0, f1) + noise_std * rng.standard_normal(n)
    return Transitions(s, a, s + delta[:, None], mode)
