"""A wall-time limit for a whole ``solve()`` (the §5.1 warm-start solves and the main one
together): an iteration callback, for IPOPT and ``sqpmethod`` alike (the latter has no
time option of its own), that asks the solver to stop once the deadline has passed."""

from __future__ import annotations

import time

import casadi as ca

#: The status of a solve stopped by the limit (IPOPT's name for the same event).
WALL_TIME_STATUS = "Maximum_WallTime_Exceeded"


class WallClock(ca.Callback):
    """``iteration_callback`` of an NLP with ``nx`` variables and ``ng`` constraint rows:
    returns 1 (stop) once the deadline given to :meth:`start` has passed."""

    def __init__(self, nx: int, ng: int) -> None:
        ca.Callback.__init__(self)
        self._nx, self._ng = int(nx), int(ng)
        self._deadline = float("inf")
        self.fired = False
        self.construct("wall_clock", {})

    def start(self, deadline: float | None) -> None:
        """Arm the clock for one solver call: stop after ``time.perf_counter()`` passes
        ``deadline`` (None: never)."""
        self._deadline = float("inf") if deadline is None else float(deadline)
        self.fired = False

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list) -> list:
        self.fired = time.perf_counter() > self._deadline
        return [1 if self.fired else 0]
