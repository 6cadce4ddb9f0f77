"""The ModeRL loop (paper Algorithm 1): settings, runs with checkpoints, sweeps.

Public API: :class:`AgentSettings`, :class:`ModeRLRun`, :func:`read_metrics`,
:func:`run_sweep`, :func:`summarise`. TensorFlow is loaded only when a run trains.
"""

from __future__ import annotations

from moderl_ocp.agent.loop import ModeRLRun, read_metrics
from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.agent.sweep import run_sweep, summarise

__all__ = ["AgentSettings", "ModeRLRun", "read_metrics", "run_sweep", "summarise"]
