"""The MPC's multiplier warm start: the last solve's constraint multipliers shifted one
step ahead for the next, possibly shorter, horizon."""

from __future__ import annotations

import numpy as np


def shift_multipliers(
    lam: np.ndarray | None, blocks: list[int], horizon_then: int, horizon_next: int
) -> np.ndarray | None:
    """``lam`` (the multipliers of a solve over ``horizon_then`` steps whose constraint rows
    come in ``blocks``, see :func:`~moderl_ocp.ocp.nlp_parts.constraint_blocks`) for a
    problem of ``horizon_next`` steps with the same constraints: every per-step block drops
    its first step and repeats its last; the one summed-risk row keeps its multiplier.
    None when ``lam`` is missing or does not have the blocks' size."""
    T = horizon_then
    size = sum(T * rows if rows else 1 for rows in blocks)
    if lam is None or lam.size != size:
        return None
    out, offset = [], 0
    for rows in blocks:
        if rows == 0:
            out.append(lam[offset : offset + 1])
            offset += 1
            continue
        block = lam[offset : offset + rows * T].reshape(T, rows)[1:]  # column-major (rows, T)
        offset += rows * T
        if len(block) == 0:
            block = np.zeros((1, rows))
        while len(block) < horizon_next:
            block = np.vstack([block, block[-1:]])
        out.append(block[:horizon_next].ravel())
    return np.concatenate(out)
