"""The CasADi functions a trajectory problem is built from, and how to get them.

The transcription never looks inside a model: it needs a one-step moment-matching
function, a mode-probability function and (for the exploring strategies) an entropy
function over the trajectory's state means. :class:`ModelFunctions` bundles them. Build
one from an exported model with :func:`ModelFunctions.from_snapshot` (or
:func:`load_model` for a ``models/<name>`` directory), or from hand-written CasADi
functions (see :mod:`moderl_ocp.testing.models`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca

from moderl_ocp.checks import existing_path

EntropyFactory = Callable[[str, int], ca.Function]
"""(kind, num_points) -> Function(means (Ds, num_points)) -> entropy (1, 1)."""


def _check_function(name: str, fn: Any, n_in: int, n_out: int) -> None:
    if not isinstance(fn, ca.Function):
        raise TypeError(f"ModelFunctions.{name} must be a casadi.Function; got {type(fn).__name__}")
    if fn.n_in() != n_in or fn.n_out() != n_out:
        raise ValueError(
            f"ModelFunctions.{name} must have {n_in} inputs and {n_out} outputs; "
            f"got {fn.n_in()} and {fn.n_out()}"
        )


@dataclass(frozen=True)
class ModelFunctions:
    """The symbolic model a trajectory problem is transcribed from.

    Attributes:
        step: ``(mean (Ds,1), cov (Ds,Ds), action (Du,1)) -> (mean_next (Ds,1),
            cov_next (Ds,Ds))``, moment matching through the desired mode (paper Eq. 32).
        mode_probability: ``(mean (Ds,1), cov (Ds,Ds)) -> prob (1,1)`` = Pr(α = k*).
        entropy: factory ``(kind, num_points) -> Function(means (Ds, num_points)) ->
            (1,1)`` for kind ``joint``/``myopic``/``aleatoric``; None if the model has
            none (then only the greedy strategies can be used). Results are cached.
        state_dim: Ds.
        action_dim: Du.
        desired_mode: the mode k* the probability refers to.
        mode_probability_variant: the name of the variant ``mode_probability`` implements.
        scenario: the scenario the model was trained on, if known (a
            :class:`moderl_ocp.envs.Scenario` or None).
        source: where the functions came from (a path or a description).
        propagation: how ``step`` propagates the state distribution: ``exact`` (moment
            matching) or an approximation (``linearized``, ``mean``; see
            :mod:`moderl_ocp.export.propagation` and :meth:`with_propagation`).
    """

    step: ca.Function
    mode_probability: ca.Function
    entropy: EntropyFactory | None
    state_dim: int
    action_dim: int
    desired_mode: int = 0
    mode_probability_variant: str = "paper"
    scenario: Any = None
    source: str = ""
    propagation: str = "exact"
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_function("step", self.step, 3, 2)
        _check_function("mode_probability", self.mode_probability, 2, 1)
        ds, du = int(self.state_dim), int(self.action_dim)
        if ds < 1 or du < 1:
            raise ValueError(f"state_dim and action_dim must be >= 1; got {ds}, {du}")
        expected = [(ds, 1), (ds, ds), (du, 1)]
        got = [(self.step.size1_in(i), self.step.size2_in(i)) for i in range(3)]
        if got != expected:
            raise ValueError(f"ModelFunctions.step inputs must have shapes {expected}; got {got}")
        got_out = [(self.step.size1_out(i), self.step.size2_out(i)) for i in range(2)]
        if got_out != expected[:2]:
            raise ValueError(
                f"ModelFunctions.step outputs must have shapes {expected[:2]}; got {got_out}"
            )

    def entropy_function(self, kind: str, num_points: int) -> ca.Function:
        """The (cached) entropy function of ``kind`` over ``num_points`` state means."""
        if self.entropy is None:
            raise ValueError(
                f"this model ({self.source or 'ModelFunctions'}) provides no entropy functions; "
                "use strategy 'greedy' or 'greedy_constrained'"
            )
        key = ("entropy", kind, int(num_points))
        if key not in self._cache:
            fn = self.entropy(kind, int(num_points))
            _check_function(f"entropy({kind!r}, {num_points})", fn, 1, 1)
            self._cache[key] = fn
        return self._cache[key]

    def with_mode_probability(self, variant: str) -> ModelFunctions:
        """The same model with another mode-probability variant (needs a snapshot source)."""
        if variant == self.mode_probability_variant:
            return self
        builder = self._cache.get("prob_builder")
        if builder is None:
            raise ValueError(
                f"these ModelFunctions implement mode probability {self.mode_probability_variant!r} "
                f"only; cannot switch to {variant!r}"
            )
        return self._replaced(mode_probability=builder(variant), mode_probability_variant=variant)

    def with_marks(
        self, marks: Any, length: float, axes: tuple[int, ...] | None = None
    ) -> ModelFunctions:
        """The same model whose mode probability keeps clear of the violation ``marks``
        (N, Ds) at length ``length``, measured on the state coordinates ``axes`` (None:
        all; :mod:`moderl_ocp.ocp.marks`); ``self`` for no marks. A later
        :meth:`with_mode_probability` keeps the marks."""
        from moderl_ocp.ocp.marks import check_marks, mark_axes, marked_mode_probability

        pts = check_marks(marks, self.state_dim, length)
        mark_axes(axes, self.state_dim)
        if len(pts) == 0:
            return self
        builder = self._cache.get("prob_builder")
        out = self._replaced(mode_probability=marked_mode_probability(
            self.mode_probability, pts, length, axes))  # fmt: skip
        if builder is not None:
            out._cache["prob_builder"] = lambda variant: marked_mode_probability(
                builder(variant), pts, length, axes
            )
        return out

    def with_propagation(self, kind: str) -> ModelFunctions:
        """The same model with another state propagation: ``exact`` (moment matching),
        ``linearized`` or ``mean`` (see :mod:`moderl_ocp.export.propagation`; needs a
        snapshot source, i.e. :meth:`from_snapshot` or :func:`load_model`)."""
        from moderl_ocp.export.propagation import PROPAGATIONS

        if kind not in PROPAGATIONS:
            raise ValueError(f"propagation must be one of {PROPAGATIONS}; got {kind!r}")
        if kind == self.propagation:
            return self
        builder = self._cache.get("step_builder")
        if builder is None:
            raise ValueError(
                f"these ModelFunctions ({self.source or 'hand-written'}) have propagation "
                f"{self.propagation!r} only; cannot switch to {kind!r}"
            )
        key = ("step", kind)
        if key not in self._cache:
            self._cache[key] = builder(kind)
        return self._replaced(step=self._cache[key], propagation=kind)

    def _replaced(self, **changes: Any) -> ModelFunctions:
        """A copy with ``changes``, keeping the builders but no function built for the old."""
        builders = {k: v for k, v in self._cache.items() if str(k).endswith("_builder")}
        return replace(self, _cache=builders, **changes)

    @classmethod
    def from_snapshot(
        cls, snapshot: Any, mode_probability: str = "paper", pessimism: float = 0.0
    ) -> ModelFunctions:
        """Functions of an exported model (a :class:`moderl_ocp.export.ModelSnapshot`).

        Args:
            snapshot: the model snapshot.
            mode_probability: ``paper`` or ``integrated`` (see ``export.mode_probability``).
            pessimism: κ ≥ 0, the mode probability's lower confidence bound on the gating
                latent (``export.mode_probability``); 0 is the probability itself.
        """
        from moderl_ocp import export

        scenario = _task_of(getattr(snapshot, "scenario", None))

        def prob_builder(variant: str) -> ca.Function:
            return export.mode_probability(snapshot, variant=variant, pessimism=pessimism)

        def entropy(kind: str, num_points: int) -> ca.Function:
            return export.gating_entropy(snapshot, kind=kind, num_points=num_points)

        def step_builder(kind: str) -> ca.Function:
            if kind == "exact":
                return export.state_propagation_step(snapshot)
            from moderl_ocp.export.propagation import approximate_propagation_step

            return approximate_propagation_step(snapshot, kind)

        return cls(
            step=export.state_propagation_step(snapshot),
            mode_probability=prob_builder(mode_probability),
            entropy=entropy,
            state_dim=int(snapshot.state_dim),
            action_dim=int(snapshot.action_dim),
            desired_mode=int(snapshot.desired_mode),
            mode_probability_variant=mode_probability,
            scenario=scenario,
            source=str(getattr(snapshot, "source", "") or "snapshot"),
            _cache={"prob_builder": prob_builder, "step_builder": step_builder},
        )


#: keys of a snapshot's scenario record that only describe it (names, sizes), not a task
_DESCRIPTIVE_KEYS = frozenset({"name", "dt", "horizon"})


def _task_of(record: Any) -> Any:
    """The Scenario or Task a snapshot's ``scenario`` record describes. A record that only
    names the task (keys among name, dt, horizon) gives None; any other record must be a
    whole Scenario or Task record, else a ValueError names what is wrong with it."""
    if record is None or hasattr(record, "to_dict"):
        return record
    if not isinstance(record, dict):
        raise ValueError(
            "the snapshot's scenario must be a Scenario or Task record (a JSON object); "
            f"got {record!r} ({type(record).__name__})"
        )
    if set(record) <= _DESCRIPTIVE_KEYS:
        return None
    from moderl_ocp.envs import Scenario, Task

    try:
        return Scenario.from_dict(record)
    except (TypeError, ValueError, KeyError, AttributeError) as as_scenario:
        try:
            return Task.from_dict(record)
        except (TypeError, ValueError, KeyError, AttributeError) as as_task:
            raise ValueError(
                "the snapshot's scenario record is neither a Scenario ("
                f"{type(as_scenario).__name__}: {as_scenario}) nor a Task ("
                f"{type(as_task).__name__}: {as_task})"
            ) from None


def load_model(path: str | Path, mode_probability: str = "paper") -> ModelFunctions:
    """:class:`ModelFunctions` of an exported model directory (e.g. ``models/paper_full``)."""
    from moderl_ocp import export
    from moderl_ocp.export.io import SNAPSHOT_META

    p = existing_path("model directory", path, kind="any", error=ValueError)
    snapshot = export.load_snapshot(p)
    try:
        _task_of(snapshot.scenario)
    except ValueError as err:
        raise ValueError(f"{p / SNAPSHOT_META}: {err}") from None
    fns = ModelFunctions.from_snapshot(snapshot, mode_probability=mode_probability)
    object.__setattr__(fns, "source", str(p))
    fns._cache["snapshot"] = snapshot
    return fns
