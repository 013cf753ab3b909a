"""The vehicle model of n ASOCs: numpy in, numpy out, no ROS.

State vector (length ``6 + 3n``), SI units::

    x = [X, Y, phi,                 # body pose in the inertial (odom) frame [m, m, rad]
         Xdot, Ydot, phidot,        # body velocity in the inertial frame [m/s, m/s, rad/s]
         alpha_1 .. alpha_n,        # absolute caster headings [rad] (not relative to the body)
         theta_1r, theta_1l, ...]   # wheel angles, right then left of each caster [rad]

Wheel torques ``tau`` (2n,) [N m] use the same joint order: right then left
wheel of caster 0, then caster 1, and so on; a positive torque drives the
caster forward along its heading.

Two variants of the dynamics share everything but the caster's rotating-frame
terms: ``"paper"`` is eqs. (24)-(26) and (29)-(31) as published; ``"exact"``
adds ``g_i`` (docs/model.md, "Two variants"), the model of a real rigid-body vehicle.

Example::

    from asoc_ugv_sim import AsocModel, VehicleParams
    model = AsocModel(VehicleParams.table2(), variant="exact")
    x = model.initial_state(pose=(0, 0, 0), caster_headings=0.0)
    tau = model.inverse_dynamics(x, accel=[1.0, 0.0, 0.0])
    print(model.forward_dynamics(x, tau))      # -> [1, 0, 0]
    model.step(x, tau, dt=1e-3, steps=1000)    # 1 s, in place
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from . import _kernels
from .params import VehicleParams

__all__ = ["AsocModel", "ModelVariant", "all_finite", "wrap_angle"]

ModelVariant = Literal["exact", "paper"]
_VARIANTS = ("exact", "paper")
_TWO_PI = 2.0 * np.pi


def _check_steps(steps: int) -> int:
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        msg = f"steps must be an integer >= 0, got {steps!r}"
        raise ValueError(msg)
    return int(steps)


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap to (-pi, pi] [rad]: the package's one angle wrap (its compiled twin: ``_kernels.wrap_angle_kernel``).

    ``a - 2 pi rint(a / 2 pi)`` returns an angle already in range unchanged, bit for bit
    (a small tracking error stays exact: ``pi - mod(pi - a, 2 pi)`` would round 1e-20 to 0).
    """
    if isinstance(angle, float):  # a scalar (the laws' heading error, every tick): no array round trip
        angle = float(angle)  # (a numpy float64 in Python floats: the same value, cheaper operations)
        w = angle - _TWO_PI * round(angle / _TWO_PI)  # round() halves to even, as np.rint
        return float(w + _TWO_PI if w <= -math.pi else w)
    a = np.asarray(angle, dtype=float)
    wrapped = a - _TWO_PI * np.rint(a / _TWO_PI)
    wrapped = np.where(wrapped <= -np.pi, wrapped + _TWO_PI, wrapped)  # -pi itself -> pi
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def all_finite(*arrays: np.ndarray | Sequence[float]) -> bool:
    """True if every value of every 1-D array (or sequence of floats) is finite.

    For the few small arrays of a control tick: about 0.8 us an array against 3 us for
    ``np.isfinite(a).all()`` (the checks of one lock-step period add up).
    """
    isfinite = math.isfinite
    for a in arrays:
        values = (a.tolist() if a.ndim == 1 else a.ravel().tolist()) if isinstance(a, np.ndarray) else a
        if not all(map(isfinite, values)):
            return False
    return True


class AsocModel:
    """Forward and inverse dynamics and integration of one vehicle design.

    Parameters
    ----------
    params : VehicleParams
        The vehicle.
    variant : {"exact", "paper"}
        ``"exact"`` includes the caster's rotating-frame terms; ``"paper"`` is the
        model as published.
    """

    def __init__(self, params: VehicleParams, variant: ModelVariant = "exact") -> None:
        if variant not in _VARIANTS:
            msg = f"variant must be one of {_VARIANTS}, got {variant!r}"
            raise ValueError(msg)
        self.params = params
        self.variant: ModelVariant = variant
        self.n = params.n_casters
        self.nx = 6 + 3 * params.n_casters
        self._exact = variant == "exact"
        self._prm = np.array(
            [
                params.chassis_mass,
                params.chassis_inertia,
                params.caster_mass,
                params.caster_inertia,
                params.caster_com_offset,
                params.wheel_split,
                params.caster_offset,
                params.wheel_radius,
                params.wheel_inertia,
                params.gear_ratio,
            ]
        )
        self._pts = np.ascontiguousarray(params.mount_points)
        self._work = np.empty((6, self.nx))
        self._acc = np.empty(3)
        self._alpha_dot = np.empty(self.n)
        self._omega = np.empty(2 * self.n)

    # -- state helpers -------------------------------------------------------------------------

    def initial_state(
        self,
        pose: Sequence[float] = (0.0, 0.0, 0.0),
        velocity: Sequence[float] = (0.0, 0.0, 0.0),
        caster_headings: float | Sequence[float] = 0.0,
    ) -> np.ndarray:
        """Make a state at ``pose`` with absolute caster headings ``alpha`` [rad] and wheel angles 0."""
        x = np.zeros(self.nx)
        x[0:3] = pose
        x[3:6] = velocity
        x[6 : 6 + self.n] = np.broadcast_to(np.asarray(caster_headings, dtype=float), (self.n,))
        return x

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Split ``x`` into views: pose (3,), velocity (3,), alpha (n,), wheel angles (2n,)."""
        n = self.n
        return x[0:3], x[3:6], x[6 : 6 + n], x[6 + n :]

    def _check_state(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.nx,):
            msg = f"state must have shape ({self.nx},) for {self.n} casters, got {x.shape}"
            raise ValueError(msg)
        return x

    def _check_tau(self, tau: np.ndarray | Sequence[float]) -> np.ndarray:
        tau = np.ascontiguousarray(tau, dtype=float)
        if tau.shape != (2 * self.n,):
            msg = f"tau must have shape ({2 * self.n},), got {tau.shape}"
            raise ValueError(msg)
        return tau

    # -- kinematics ----------------------------------------------------------------------------

    def caster_rates(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(alpha_dot (n,) [rad/s], wheel speeds omega (2n,) [rad/s]) at state ``x``, eqs. (1)-(5)."""
        x = self._check_state(x)
        self.forward_dynamics(x, np.zeros(2 * self.n))
        return self._alpha_dot.copy(), self._omega.copy()

    def kinetic_energy(self, x: np.ndarray) -> float:
        """Kinetic energy of body, casters and wheels [J]."""
        pose, velocity, alpha, _ = self.split(self._check_state(x))
        return float(_kernels.kinetic_energy(pose[2], velocity, alpha, self._prm, self._pts))

    # -- dynamics ------------------------------------------------------------------------------

    def forward_dynamics(self, x: np.ndarray, tau: np.ndarray | Sequence[float]) -> np.ndarray:
        """Body acceleration ``Xddot`` (3,) under wheel torques ``tau`` (2n,) [N m], eq. (24)."""
        pose, velocity, alpha, _ = self.split(self._check_state(x))
        tau = self._check_tau(tau)
        _kernels.forward(
            pose[2], velocity, alpha, tau, self._prm, self._pts, self._exact, self._acc, self._alpha_dot, self._omega
        )
        return self._acc.copy()

    def inverse_dynamics(self, x: np.ndarray, accel: np.ndarray | Sequence[float]) -> np.ndarray:
        """Wheel torques (2n,) [N m] that give body acceleration ``accel`` (3,), eqs. (29)-(31)."""
        pose, velocity, alpha, _ = self.split(self._check_state(x))
        accel = np.ascontiguousarray(accel, dtype=float)
        if accel.shape != (3,):
            msg = f"accel must have shape (3,), got {accel.shape}"
            raise ValueError(msg)
        tau = np.empty(2 * self.n)
        _kernels.inverse(pose[2], velocity, alpha, accel, self._prm, self._pts, self._exact, tau)
        return tau

    def torque_map(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The affine map of eq. (24) at state ``x``: ``Xddot = A tau + c``; returns ``(A (3, 2n), c (3,))``.

        ``A`` [1/(kg m), 1/(kg m^2)] maps the wheel torques [N m] to the body
        acceleration, ``c`` is the acceleration at zero torque (the velocity terms).
        The torque distributions of ``asoc_ugv_control.distribution`` work on it.
        """
        pose, velocity, alpha, _ = self.split(self._check_state(x))
        amat = np.empty((3, 2 * self.n))
        c = np.empty(3)
        _kernels.torque_map(pose[2], velocity, alpha, self._prm, self._pts, self._exact, amat, c)
        return amat, c

    def derivative(self, x: np.ndarray, tau: np.ndarray | Sequence[float]) -> np.ndarray:
        """State derivative dx/dt (6 + 3n,) under torques ``tau`` (python-control's ``updfcn``)."""
        x = self._check_state(x)
        acc = self.forward_dynamics(x, tau)
        return np.concatenate((self.split(x)[1], acc, self._alpha_dot, self._omega))

    # -- integration ---------------------------------------------------------------------------

    def step(self, x: np.ndarray, tau: np.ndarray | Sequence[float], dt: float, steps: int = 1) -> np.ndarray:
        """Advance ``x`` in place by ``steps`` RK4 steps of ``dt`` [s] with ``tau`` held; returns ``x``.

        The model object keeps scratch buffers: use one model per thread.

        Classical RK4 with a fixed step: the state is minimal (the no-slip
        constraints are built into it, so there is nothing to project back), the
        right-hand side is smooth, and a fixed step keeps the simulator
        deterministic and its cost per step constant. At dt = 1 ms its error is
        far below MuJoCo's contact creep (docs/benchmarks.md, section 2).
        """
        if not isinstance(x, np.ndarray) or x.dtype != np.float64 or not x.flags.c_contiguous or x.shape != (self.nx,):
            msg = f"x must be a C-contiguous float64 array of shape ({self.nx},) (it is advanced in place)"
            raise ValueError(msg)
        if not dt > 0.0:
            msg = f"dt must be > 0 [s], got {dt!r}"
            raise ValueError(msg)
        tau = self._check_tau(tau)
        _kernels.rk4_steps(x, tau, float(dt), _check_steps(steps), self._prm, self._pts, self._exact, self._work)
        return x

    def step_batch(self, xs: np.ndarray, taus: np.ndarray, dt: float, steps: int = 1) -> np.ndarray:
        """Advance many vehicles ``xs`` (N, 6 + 3n) in place under ``taus`` (N, 2n); uses all cores."""
        if not isinstance(xs, np.ndarray) or xs.dtype != np.float64 or not xs.flags.c_contiguous:
            msg = "xs must be a C-contiguous float64 array (it is advanced in place)"
            raise ValueError(msg)
        if xs.shape[1:] != (self.nx,):  # also refuses 1-D and 3-D arrays
            msg = f"xs must have shape (N, {self.nx}), got {xs.shape}"
            raise ValueError(msg)
        taus = np.ascontiguousarray(taus, dtype=float)
        if taus.shape != (xs.shape[0], 2 * self.n):
            msg = f"taus must have shape ({xs.shape[0]}, {2 * self.n}), got {taus.shape}"
            raise ValueError(msg)
        if not dt > 0.0:
            msg = f"dt must be > 0 [s], got {dt!r}"
            raise ValueError(msg)
        _kernels.rk4_steps_batch(xs, taus, float(dt), _check_steps(steps), self._prm, self._pts, self._exact)
        return xs

    def swivel_angles(self, x: np.ndarray) -> np.ndarray:
        """Swivel joint angles ``alpha_i - phi`` wrapped to (-pi, pi] [rad], as in JointState."""
        pose, _, alpha, _ = self.split(x)
        return np.asarray(wrap_angle(alpha - pose[2]))
