"""Quadrotor dynamics: the SINGER 10-state model, evaluated batched in NumPy and symbolically in CasADi."""

from __future__ import annotations

from singer_core.lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "params": ("DroneParams",),
    "quadrotor": (
        "INPUT_DIM", "STATE_DIM", "THETA_DIM", "DynamicsError", "casadi_step_function", "clip_input",
        "hover_input", "hover_state", "rk4_step", "step", "xdot_casadi", "xdot_np",
    ),
})
