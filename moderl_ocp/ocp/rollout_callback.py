"""A rollout node whose value and Jacobian are computed once per point and shared.

IPOPT asks for f, g, ∇f and ∂g separately; with single shooting each of them would roll
the moment-matching chain out again (and ∇f and ∂g would each differentiate it). The
:class:`CachedRollout` callback wraps ``(A, s0) -> vec(means, covs)`` so that all four
share one rollout per point and one forward-mode Jacobian per point (cached on the
argument bytes). The costs, mode probabilities and entropy stay ordinary CasADi
expressions on its output. Derivatives with respect to ``s0`` are reported as zero: the
start state is an ``opti.parameter`` and IPOPT never differentiates with respect to it.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np


class CachedJacobian(ca.Callback):
    """(A, p, out) -> (d out / d A (dense), d out / d p = 0), served from the owner's cache.

    ``owner`` provides ``sp_actions``, ``n_out`` and ``jacobian(A, p)``; ``second`` is the
    sparsity of its second input (the start state, or a parameter vector)."""

    def __init__(self, owner: Any, name: str, second: ca.Sparsity) -> None:
        ca.Callback.__init__(self)
        self._owner = owner
        self._second = second
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 3

    def get_n_out(self) -> int:
        return 2

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        o = self._owner
        return [o.sp_actions, self._second, ca.Sparsity.dense(o.n_out, 1)][i]

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        o = self._owner
        if i == 0:
            return ca.Sparsity.dense(o.n_out, o.sp_actions.numel())
        return ca.Sparsity(o.n_out, self._second.numel())

    def eval(self, args):
        return [ca.DM(self._owner.jacobian(args[0], args[1])), ca.DM(self.get_sparsity_out(1))]


class CachedRollout(ca.Callback):
    """``(A (Du, T), s0 (Ds, 1)) -> y = [vec(means_next (Ds, T)); vec(covs_next (Ds, Ds T))]``.

    Args:
        step: the model's one-step moment-matching Function.
        horizon: T.
        name: the callback's name.
        jacobian: ``stagewise`` (default): one Jacobian of the step per stage (the T stage
            Jacobians are one ``Function.map`` call, cost linear in T), chained in numpy,
            G_t = [J^x_t G_{t−1}, J^a_t] (O(n² Du T²) flops for n = Ds + Ds(Ds+1)/2, the
            covariances' lower triangles, above Ds = 2, n = Ds + Ds² up to it; tiny next
            to the step's O(Ds² M² D)); ``chain``: CasADi's forward-mode Jacobian of the
            whole ``mapaccum`` rollout (T·Du directions through T steps, cost ∝ T²).
            Both give the same matrix to rounding.
    """

    def __init__(
        self,
        step: ca.Function,
        horizon: int,
        name: str = "cached_rollout",
        jacobian: str = "stagewise",
    ) -> None:
        ca.Callback.__init__(self)
        if jacobian not in ("stagewise", "chain"):
            raise ValueError(f"jacobian must be 'stagewise' or 'chain'; got {jacobian!r}")
        ds, du = step.size1_in(0), step.size1_in(2)
        self.ds, self.du, self.horizon = ds, du, horizon
        self.jacobian_mode = jacobian
        A = ca.MX.sym("A", du, horizon)
        s0 = ca.MX.sym("s0", ds)
        mn, cn = step.mapaccum("rollout", horizon, 2, {})(s0, ca.MX.zeros(ds, ds), A)
        y = ca.vertcat(ca.vec(mn), ca.vec(cn))
        self.n_out = int(y.size1())
        self.sp_actions, self.sp_start = A.sparsity(), s0.sparsity()
        self._value = ca.Function("rollout_value", [A, s0], [y])
        if jacobian == "chain":
            self._value_jac = ca.Function("rollout_jac", [A, s0], [y, ca.jacobian(y, ca.vec(A))])
        else:
            # per-stage Jacobian of z' = [mean'; tril cov'] wrt [mean; tril cov; action]:
            # the covariances are symmetric, so their lower triangles carry them, and the
            # Jacobian needs Ds + Ds(Ds+1)/2 + Du directions instead of Ds + Ds² + Du
            # (Ds = 4: 38 → 28 ms per rollout Jacobian). At Ds ≤ 2 the full vec(cov) is
            # kept (one direction of eight), so the paper's plans stay bit for bit.
            tril, self._cov_full = self._cov_coordinates(ds)  # computed once, used per chain
            self._n_stage = ds + len(tril)
            m, t, a = ca.MX.sym("m", ds), ca.MX.sym("t", len(tril)), ca.MX.sym("a", du)
            S = ca.reshape(t, ds, ds) if ds <= 2 else ca.tril2symm(ca.MX(ca.Sparsity.lower(ds), t))
            m1, S1 = step(m, S, a)
            z1 = ca.vertcat(m1, ca.vec(S1)[tril])
            jstep = ca.Function("stage_jac", [m, t, a], [ca.jacobian(z1, ca.vertcat(m, t, a))])
            prev_m = ca.horzcat(s0, mn[:, : horizon - 1])
            prev_S = ca.horzcat(ca.MX.zeros(ds, ds), cn[:, : ds * (horizon - 1)])
            prev_t = ca.reshape(prev_S, ds * ds, horizon)[tril, :]
            J = jstep.map(horizon)(prev_m, prev_t, A)  # (n, (n + du) T), n = Ds + Ds(Ds+1)/2
            self._value_jac = ca.Function("rollout_stage_jac", [A, s0], [y, J])
        self._kv: bytes | None = None
        self._kj: bytes | None = None
        self._v = self._j = None
        self.n_evaluations = 0
        self.n_jacobians = 0
        self._jac_cb: CachedJacobian | None = None
        self.construct(name, {"enable_fd": False})

    def split(self, y: ca.MX) -> tuple[ca.MX, ca.MX]:
        """(means_next (Ds, T), covs_next (Ds, Ds T)) from the output y."""
        n = self.ds * self.horizon
        return ca.reshape(y[:n], self.ds, self.horizon), ca.reshape(
            y[n:], self.ds, self.ds * self.horizon
        )

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return [self.sp_actions, self.sp_start][i]

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.n_out, 1)

    @staticmethod
    def _key(a, s) -> bytes:
        return np.asarray(a, dtype=np.float64).tobytes() + np.asarray(s, dtype=np.float64).tobytes()

    def eval(self, args):
        key = self._key(args[0], args[1])
        if key != self._kv:
            self.n_evaluations += 1
            self._kv, self._v = key, self._value(args[0], args[1])
        return [self._v]

    def jacobian(self, a, s) -> ca.DM:
        """d y / d vec(A) at (a, s), computed once per point (also caches the value)."""
        j = self.jacobian_array(a, s)
        return j if isinstance(j, ca.DM) else ca.DM(j)

    def jacobian_array(self, a, s) -> np.ndarray | ca.DM:
        """:meth:`jacobian` without the conversion to a DM (a numpy array if stagewise)."""
        key = self._key(a, s)
        if key != self._kj:
            self.n_jacobians += 1
            v, j = self._value_jac(a, s)
            if self.jacobian_mode == "stagewise":
                j = self._chain(j.full())
            self._kj, self._j = key, j
            self._kv, self._v = key, v
        return self._j

    @staticmethod
    def _cov_coordinates(ds: int) -> tuple[list[int], np.ndarray]:
        """(rows, full): the column-major positions in vec(S) (Ds × Ds) that carry the
        covariance in the stage Jacobians, and for every entry of vec(S) its coordinate.
        For Ds > 2 the lower triangle in the order of ``Sparsity.lower(ds)``'s nonzeros,
        entry (i, j) taking the coordinate of (max, min); for Ds ≤ 2 all of vec(S)."""
        if ds <= 2:
            return list(range(ds * ds)), np.arange(ds * ds)
        rows = [i + ds * j for j in range(ds) for i in range(j, ds)]
        pos = {k: p for p, k in enumerate(rows)}
        full = np.array([pos[max(i, j) + ds * min(i, j)] for j in range(ds) for i in range(ds)])
        return rows, full

    def _chain(self, J: np.ndarray) -> np.ndarray:
        """d y / d vec(A) from the T stage Jacobians J (n, (n + Du) T) in the coordinates
        of :meth:`_cov_coordinates`, n = Ds + their number."""
        ds, du, T = self.ds, self.du, self.horizon
        n, full = self._n_stage, ds + self._cov_full
        out = np.zeros((self.n_out, du * T))
        mean_rows, cov_rows = np.arange(ds), np.arange(ds * ds)
        G = np.zeros((n, 0))
        for t in range(T):
            Jt = J[:, (n + du) * t : (n + du) * (t + 1)]
            G = np.hstack([Jt[:, :n] @ G, Jt[:, n:]])  # (n, du (t + 1))
            cols = slice(0, du * (t + 1))
            out[ds * t + mean_rows, cols] = G[:ds]
            out[ds * T + ds * ds * t + cov_rows, cols] = G[full]
        return out

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac_cb = CachedJacobian(self, name + "_cb", self.sp_start)
        x = [ca.MX.sym(n, self._jac_cb.sparsity_in(i)) for i, n in enumerate(inames)]
        return ca.Function(name, x, self._jac_cb.call(x), inames, onames, opts)
