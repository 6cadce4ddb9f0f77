"""Mode-constrained trajectory optimisation (paper Eq. 16-18) with CasADi Opti + IPOPT, and MPC.

No TensorFlow is imported here. Typical use::

    from moderl_ocp.ocp import OCPProblem, TrajectoryOptimizer, load_model

    model = load_model("models/paper_d0")
    problem = OCPProblem.from_task(model.scenario, strategy="moderl", beta=10.0, delta=0.3)
    result = TrajectoryOptimizer(model, problem).solve()
    result.actions, result.means, result.mode_probs, result.status

See docs/ocp.md.
"""

from moderl_ocp.ocp.model import ModelFunctions, load_model
from moderl_ocp.ocp.mpc import MPC, MPCSettings, MPCStep
from moderl_ocp.ocp.problem import (
    STRATEGIES,
    OCPProblem,
    constraint_level,
    recovery_levels,
)
from moderl_ocp.ocp.result import OCPResult
from moderl_ocp.ocp.rti import RTISettings
from moderl_ocp.ocp.solver_settings import SolverSettings
from moderl_ocp.ocp.transcription import TrajectoryOptimizer

__all__ = [
    "MPC",
    "STRATEGIES",
    "MPCSettings",
    "MPCStep",
    "ModelFunctions",
    "OCPProblem",
    "OCPResult",
    "RTISettings",
    "SolverSettings",
    "TrajectoryOptimizer",
    "constraint_level",
    "load_model",
    "recovery_levels",
]
