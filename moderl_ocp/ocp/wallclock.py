"""A wall-time limit for CasADi's ``sqpmethod``, which has no time option of its own: an
iteration callback that asks the solver to stop once the limit has passed (IPOPT gets its
own ``max_wall_time`` instead)."""

from __future__ import annotations

import time

import casadi as ca

#: The status of a solve stopped by the limit (IPOPT's name for the same event).
WALL_TIME_STATUS = "Maximum_WallTime_Exceeded"


class WallClock(ca.Callback):
    """``iteration_callback`` of an NLP with ``nx`` variables and ``ng`` constraint rows:
    returns 1 (stop) once ``limit_s`` seconds have passed since :meth:`start`."""

    def __init__(self, nx: int, ng: int, limit_s: float) -> None:
        ca.Callback.__init__(self)
        self._nx, self._ng, self.limit_s = int(nx), int(ng), float(limit_s)
        self._t0 = time.perf_counter()
        self.fired = False
        self.construct("wall_clock", {})

    def start(self) -> None:
        """Restart the clock (call before every solve)."""
        self._t0 = time.perf_counter()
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
        self.fired = time.perf_counter() - self._t0 > self.limit_s
        return [1 if self.fired else 0]
