"""The wheel motors' torque-speed envelope, without ROS: what a DC gearmotor can deliver at a wheel speed.

The motor assumption (docs/model.md, "Actuators"): a brushed DC motor with a gearbox,
seen at the wheel, with stall torque ``tau_s`` [N m] and no-load speed ``w0`` [rad/s].
With the supply voltage fixed, the torque it can produce falls linearly with speed:

    |tau| <= tau_s (1 - |w| / w0)      while driving (tau and w of the same sign),

and no drive at all beyond ``w0``. A torque that opposes the motion (braking, or any torque
at rest) stays allowed up to ``tau_s``: the driver can brake at its current limit at any
speed. ``math.inf`` for either figure removes that part of the limit.

Example::

    limits = MotorLimits(stall_torque=10.0, no_load_speed=75.0)
    tau = limits.clamp(command, omega)      # a new array, the torques the wheels get
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["MotorLimits", "available_torque"]


def available_torque(omega: np.ndarray, stall_torque: float, no_load_speed: float) -> np.ndarray:
    """Most driving torque [N m] of each wheel at the wheel speeds ``omega`` [rad/s] (a new array).

    ``tau_s (1 - |w| / w0)``, clipped at 0 beyond ``w0``: ``tau_s`` at rest, ``tau_s / 2``
    at ``w0 / 2``, 0 at and beyond ``w0``. ``no_load_speed = inf``: ``tau_s`` at every speed.
    """
    speed = np.abs(np.asarray(omega, dtype=float))
    if math.isinf(no_load_speed):
        return np.full_like(speed, stall_torque)
    fraction = np.clip(1.0 - speed / no_load_speed, 0.0, 1.0)
    if math.isinf(stall_torque):
        # inf * 0 is nan: beyond w0 there is no drive even without a torque limit
        return np.where(fraction > 0.0, math.inf, 0.0)
    return stall_torque * fraction


@njit(cache=True, nogil=True)
def _clamp(tau: np.ndarray, omega: np.ndarray, stall: float, no_load: float, out: np.ndarray) -> None:
    """:meth:`MotorLimits.clamp` compiled: the simulator calls it at every physics step (~1 us, numpy ~10 us)."""
    for i in range(tau.shape[0]):
        t = tau[i]
        bound = stall
        if t * omega[i] > 0.0:  # driving: the torque falls linearly with speed, none beyond the no-load speed
            fraction = 1.0 - abs(omega[i]) / no_load
            bound = stall * fraction if fraction > 0.0 else 0.0
        out[i] = min(max(t, -bound), bound)


@dataclass(frozen=True)
class MotorLimits:
    """The torque-speed envelope of every wheel motor (see the module docstring).

    Parameters
    ----------
    stall_torque : float
        ``tau_s`` [N m] at the wheel, > 0 (``math.inf``: no torque limit).
    no_load_speed : float
        ``w0`` [rad/s] of the wheel, > 0 (``math.inf``: no speed dependence).
    """

    stall_torque: float
    no_load_speed: float

    @property
    def speed_dependent(self) -> bool:
        """The envelope depends on the wheel speed (``no_load_speed`` is finite)."""
        return math.isfinite(self.no_load_speed)

    def bounds(self, tau: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Largest ``|tau|`` [N m] allowed for each wheel, given the sign of its torque and its speed.

        Driving (``tau * omega > 0``): :func:`available_torque`; braking, at rest or a zero
        torque: ``tau_s``.
        """
        tau = np.asarray(tau, dtype=float)
        omega = np.asarray(omega, dtype=float)
        driving = tau * omega > 0.0
        bound = np.full(tau.shape, self.stall_torque)
        if self.speed_dependent and driving.any():
            bound[driving] = available_torque(omega[driving], self.stall_torque, self.no_load_speed)
        return bound

    def clamp(self, tau: np.ndarray, omega: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Clamp the torques ``tau`` (2n,) [N m] to the envelope at the wheel speeds ``omega`` (2n,) [rad/s].

        Returns ``out`` (a new array if None) holding ``sign(tau) min(|tau|, bound)`` with the
        bound of :meth:`bounds`.
        """
        tau = np.ascontiguousarray(tau, dtype=float)
        if out is None:
            out = np.empty_like(tau)
        _clamp(tau, np.ascontiguousarray(omega, dtype=float), float(self.stall_torque), float(self.no_load_speed), out)
        return out
