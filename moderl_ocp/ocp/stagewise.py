"""Single shooting whose derivatives cost O(T) model work: the NLP as one cached node.

With single shooting every output of the NLP (objective, mode probabilities, state
bounds) is a function of the rollout y = [vec means_{1..T}; vec covs_{1..T}], and the
rollout is a function of the actions. IPOPT's constraint Jacobian ∂g/∂A is dense lower
triangular, so CasADi's AD on the composed graph needs T·Du forward directions through
every downstream function (the mode probability of all T states, the back-off, ...):
that was most of the 450 ms per iteration at T = 60. Here the chain rule is applied by
hand instead:

    ∂g/∂A = (∂g/∂y) (∂y/∂A) + ∂g/∂A|_y,      ∇f = (∂f/∂y) (∂y/∂A) + ∂f/∂A|_y

* ∂y/∂A from the T per-stage Jacobians of the step (one mapped CasADi call, see
  :class:`~moderl_ocp.ocp.rollout_callback.CachedRollout` with ``jacobian="stagewise"``);
* ∂g/∂y is block-sparse (step t's rows depend on step t's moments only), so CasADi's
  colouring gets it with ~Ds + Ds² forward sweeps whatever T; ∂f/∂y is one reverse sweep
  (the joint entropy couples all means, which is fine for a single row);
* the products are numpy/scipy.sparse.

:class:`StagewiseNLP` is a ``casadi.Callback`` ``(A (Du, T), p) -> [f; g]`` whose value and
Jacobian are cached per point, so IPOPT's f, g, ∇f and ∂g callbacks share one rollout
and one Jacobian. Derivatives with respect to the parameters p are reported as zero
(they are ``opti.parameter``s, never differentiated by IPOPT).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from moderl_ocp.ocp.rollout_callback import CachedJacobian, CachedRollout


class StagewiseNLP(ca.Callback):
    """``(A (Du, T), p (Np, 1)) -> out = [f; g] (1 + Ng, 1)`` of a single-shooting NLP.

    Args:
        step: the model's one-step moment-matching Function.
        horizon: T.
        outputs: ``(y (Ny, 1), A (Du, T), p (Np, 1)) -> (f (1, 1), g (Ng, 1))``, the NLP's
            objective and constraint expressions in terms of the rollout y (layout of
            :meth:`CachedRollout.split`), the actions and the parameters.
        start: ``p -> s0`` (a Function of the parameters giving the (Ds, 1) start state).
        name: the callback's name.
    """

    def __init__(
        self,
        step: ca.Function,
        horizon: int,
        outputs: ca.Function,
        start: ca.Function,
        name: str = "stagewise_nlp",
    ) -> None:
        ca.Callback.__init__(self)
        self.rollout = CachedRollout(step, horizon, name + "_rollout", jacobian="stagewise")
        self._outputs = outputs
        self._start = start
        y, A, p = (ca.MX.sym(n, outputs.sparsity_in(i)) for i, n in enumerate("yAp"))
        f, g = outputs(y, A, p)
        vA = ca.vec(A)
        self._outputs_jac = ca.Function(
            "nlp_outputs_jac",
            [y, A, p],
            [f, g, ca.jacobian(f, y), ca.jacobian(f, vA), ca.jacobian(g, y), ca.jacobian(g, vA)],
        )
        self.n_g = int(g.numel())
        self.n_out = 1 + self.n_g
        self.sp_actions, self.sp_params = A.sparsity(), p.sparsity()
        self._kv: bytes | None = None
        self._kj: bytes | None = None
        self._v: ca.DM | None = None
        self._j: np.ndarray | None = None
        self.n_evaluations = 0
        self.n_jacobians = 0
        self._jac_cb: CachedJacobian | None = None
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return [self.sp_actions, self.sp_params][i]

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.n_out, 1)

    @staticmethod
    def _key(a, p) -> bytes:
        return np.asarray(a, dtype=np.float64).tobytes() + np.asarray(p, dtype=np.float64).tobytes()

    def _s0(self, p) -> ca.DM:
        return self._start(p)

    def eval(self, args):
        key = self._key(args[0], args[1])
        if key != self._kv:
            self.n_evaluations += 1
            y = self.rollout._value(args[0], self._s0(args[1]))
            f, g = self._outputs(y, args[0], args[1])
            self._kv, self._v = key, ca.vertcat(f, g)
        return [self._v]

    def jacobian(self, a, p) -> np.ndarray:
        """d out / d vec(A) (1 + Ng, Du T) at (a, p), computed once per point."""
        key = self._key(a, p)
        if key != self._kj:
            self.n_jacobians += 1
            Jy = self.rollout.jacobian_array(a, self._s0(p))  # (Ny, Du T)
            y = self.rollout._v
            f, g, fy, fa, gy, ga = self._outputs_jac(y, a, p)
            grad = fy.full() @ Jy + fa.full()
            jac_g = np.asarray(_sparse(gy) @ Jy)
            if ga.nnz():  # the actions enter g directly only through user expressions
                jac_g = jac_g + ga.full()
            self._kj, self._j = key, np.vstack([grad, jac_g])
            self._kv, self._v = key, ca.vertcat(f, g)
        return self._j

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac_cb = CachedJacobian(self, name + "_cb", self.sp_params)
        x = [ca.MX.sym(n, self._jac_cb.sparsity_in(i)) for i, n in enumerate(inames)]
        return ca.Function(name, x, self._jac_cb.call(x), inames, onames, opts)


def _sparse(m: ca.DM):
    """A casadi DM as a scipy.sparse CSC matrix (dense numpy if scipy is missing)."""
    try:
        return m.sparse()
    except (AttributeError, ImportError):
        return np.array(m)
