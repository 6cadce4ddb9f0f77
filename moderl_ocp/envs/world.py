"""The world: the hidden mode regions and the transition noise of each mode.

A :class:`World` is the environment's configuration, never seen by the agent: where each
dynamic mode holds (regions, later ones win overlaps, mode 0 elsewhere), the time step,
and the per-mode Gaussian noise ε ~ N(μ_k, diag σ²_k) added to a transition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from moderl_ocp.envs.regions import (
    BallRegion,
    BoxRegion,
    ModeRegion,
    PredicateRegion,
    Region,
    region_from_dict,
    region_to_dict,
)
from moderl_ocp.envs.task import Vec, vector


@dataclass(frozen=True)
class World:
    """Mode regions and noise per mode of an environment.

    Attributes:
        dt: time step of the environment's dynamics (> 0).
        regions: the regions of the modes ≥ 1 (:mod:`moderl_ocp.envs.regions`); mode 0
            holds everywhere else; later regions win where they overlap.
        noise_mean: per mode k, the (Dn,) mean μ_k of the transition noise.
        noise_var: per mode k, the (Dn,) variances σ²_k (> 0) of the noise.
    """

    dt: float
    regions: tuple[Region, ...]
    noise_mean: tuple[Vec, ...]
    noise_var: tuple[Vec, ...]

    def __post_init__(self) -> None:
        check_world_fields(self, "World")

    @property
    def num_modes(self) -> int:
        """Number of dynamic modes K."""
        return len(self.noise_mean)

    @property
    def noise_dim(self) -> int:
        """Dn, the length of each noise vector."""
        return len(self.noise_mean[0])

    def modes_at(self, states: np.ndarray) -> np.ndarray:
        """(N,) true mode at each of (N, Ds) states (later regions win overlaps)."""
        pts = np.atleast_2d(np.asarray(states, dtype=np.float64))
        modes = np.zeros(pts.shape[0], dtype=np.int64)
        for region in self.regions:
            modes[region.contains(pts)] = region.mode
        return modes

    def mode_at(self, state: np.ndarray) -> int:
        """The true mode α(s) at one (Ds,) state."""
        s = np.asarray(state, dtype=np.float64).reshape(1, -1)
        return int(self.modes_at(s)[0])

    def to_dict(self) -> dict:
        """JSON form (the ``world`` table of a scenario file); TypeError for a predicate."""
        return {
            "dt": self.dt,
            "regions": [region_to_dict(r) for r in self.regions],
            "noise_mean": [list(m) for m in self.noise_mean],
            "noise_var": [list(v) for v in self.noise_var],
        }

    @classmethod
    def from_dict(cls, data: dict) -> World:
        """Inverse of :meth:`to_dict`; unknown or missing keys are refused by name."""
        if not isinstance(data, dict):
            raise ValueError(f"world must be a table/object; got {data!r}")
        known = {"dt", "regions", "noise_mean", "noise_var"}
        unknown, missing = sorted(set(data) - known), sorted(known - set(data) - {"regions"})
        if unknown:
            raise ValueError(f"world has unknown fields {unknown}; accepted: {sorted(known)}")
        if missing:
            raise ValueError(f"world is missing the required fields {missing}")
        return cls(
            dt=data["dt"],
            regions=tuple(data.get("regions", ())),
            noise_mean=data["noise_mean"],
            noise_var=data["noise_var"],
        )


def _legacy_region(r, where: str) -> ModeRegion:
    """A ``[mode, vertices]`` pair as a :class:`ModeRegion`, or a ValueError naming it."""
    if len(r) != 2 or not isinstance(r[1], list | tuple):
        raise ValueError(
            f"{where} must be a region table or a [mode, vertices] pair; got {list(r)!r}"
        )
    mode = r[0]
    if isinstance(mode, float) and mode.is_integer():
        mode = int(mode)  # as the legacy reader did
    try:
        return ModeRegion(mode, tuple(r[1]))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {err}") from None


def check_world_fields(obj, owner: str, noise_dim: int | None = None) -> None:
    """Validate and normalise the world fields of ``obj`` (a World or a Scenario) in place;
    ValueErrors name ``owner.field``."""
    set_ = object.__setattr__
    dt = obj.dt
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"{owner}.dt must be a positive number; got {dt!r}")
    set_(obj, "dt", float(dt))
    raw = obj.regions
    if isinstance(raw, dict) or not isinstance(raw, list | tuple):
        raise ValueError(f"{owner}.regions must be a list of regions; got {raw!r}")
    regions = tuple(
        r
        if isinstance(r, ModeRegion | BoxRegion | BallRegion | PredicateRegion)
        else (
            _legacy_region(r, f"{owner}.regions[{i}]")  # (mode, vertices) pair
            if isinstance(r, list | tuple)
            else region_from_dict(r, f"{owner}.regions[{i}]")
        )
        for i, r in enumerate(raw)
    )
    set_(obj, "regions", regions)
    if not isinstance(obj.noise_mean, list | tuple) or not isinstance(obj.noise_var, list | tuple):
        raise ValueError(
            f"{owner}.noise_mean and noise_var must be lists with one vector per mode; got "
            f"{obj.noise_mean!r}, {obj.noise_var!r}"
        )
    means = tuple(
        vector(owner, f"noise_mean[{k}]", m, noise_dim) for k, m in enumerate(obj.noise_mean)
    )
    dim = noise_dim if noise_dim is not None else (len(means[0]) if means else None)
    variances = tuple(vector(owner, f"noise_var[{k}]", v, dim) for k, v in enumerate(obj.noise_var))
    for k, m in enumerate(means):
        if len(m) != dim:
            raise ValueError(f"{owner}.noise_mean[{k}] must have {dim} entries; got {len(m)}")
    set_(obj, "noise_mean", means)
    set_(obj, "noise_var", variances)
    if len(means) != len(variances):
        raise ValueError(
            f"{owner}.noise_mean has {len(means)} modes but noise_var has {len(variances)}"
        )
    for k, v in enumerate(variances):
        if min(v) <= 0:
            raise ValueError(f"{owner}.noise_var[{k}] must be positive; got {v}")
    if len(means) < 2:
        raise ValueError(f"{owner} needs noise models for at least 2 modes; got {len(means)}")
    for i, r in enumerate(regions):
        if r.mode >= len(means):
            raise ValueError(
                f"{owner}.regions[{i}] has mode {r.mode} but noise is given for modes "
                f"0..{len(means) - 1}"
            )
