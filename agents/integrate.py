"""The one integrator every model steps with: classical fourth-order Runge–Kutta over one sampling step.

Inputs from other agents are held (or extrapolated) over the step by the caller's right-hand side, which gets the
time into the step of each stage; a second-order model stacks (position, velocity) in its last axis.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Array = np.ndarray
RightHandSide = Callable[[Array, float], Array]  # (state, seconds into the step) → its time derivative


def rk4(f: RightHandSide, y: Array, dt: float) -> Array:
    """y after one RK4 step of ẏ = f(y, s): stages at s = 0, dt/2, dt/2, dt, weighted 1, 2, 2, 1 over 6."""
    half = 0.5 * dt
    k1 = f(y, 0.0)
    k2 = f(y + half * k1, half)
    k3 = f(y + half * k2, half)
    k4 = f(y + dt * k3, dt)
    return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
