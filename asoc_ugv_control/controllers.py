"""Wheel-torque controllers for an n-ASOC vehicle: inverse dynamics and the kinematic baseline.

Both take the measured state (pose, inertial velocity, absolute caster
headings, wheel speeds) and a :class:`~asoc_ugv_control.trajectory.Reference`
and return the 2n wheel torques [N m] in the joint order of docs/architecture.md
(right then left wheel of caster 0, then caster 1, ...). Both are ROS-free and
allocate little per call (a preallocated state vector is reused), so that a
200 Hz control loop spends tens of microseconds in :meth:`compute`.

Each controller holds its *own* :class:`~asoc_ugv_sim.model.AsocModel` (its
variant, ``"paper"`` or ``"exact"``, and its own ``VehicleParams``), so the
model a controller believes in can differ from the plant it drives:
that is how model mismatch is studied (``reproduce``).

Errors are ``e = X - X_d`` (docs/model.md, correction 4); the heading error is wrapped to
(-pi, pi] so that a vehicle at phi = pi - 0.1 tracking phi_d = -pi + 0.1 sees an
error of -0.2 rad, not 2 pi - 0.2.

Torque limit: ``torque_limit`` [N m] is a float, ``math.inf`` (the default)
for none. A finite limit clips every wheel torque to ``[-limit, +limit]``
independently (each motor saturates on its own; the direction of the commanded
body force is then not preserved) and every clipped value is counted in
:attr:`saturation_count`.

Torque distribution (inverse dynamics only, ``torque_distribution``): how the
2n wheel torques are chosen for the 3 body accelerations of eq. (32):
``"paper"`` (eq. (27), the default: it reproduces the paper), ``"min_norm"``
(the smallest torques) or ``"bounded"`` (the smallest torques within the limit,
a QP, instead of clipping); see :mod:`asoc_ugv_control.distribution`. With
``"bounded"`` no torque is ever clipped, and :attr:`saturation_count` counts
the torques the QP holds at the limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from asoc_ugv_sim.model import AsocModel, all_finite, wrap_angle

from . import _loop_kernels
from .distribution import DISTRIBUTIONS, YAW_WEIGHT, Distribution
from .trajectory import Reference

__all__ = ["ControllerError", "InverseDynamicsController", "KinematicController"]

_TWO_PI = 2.0 * math.pi
Vector = np.ndarray | Sequence[float]


class ControllerError(ValueError):
    """A controller parameter is invalid (gain, limit)."""


def _gain(name: str, value: float | Sequence[float], *, allow_zero: bool, unit: str) -> np.ndarray:
    """A scalar or per-axis (X, Y, phi) gain as a (3,) array, validated."""
    try:
        g = np.array(np.broadcast_to(np.asarray(value, dtype=float), (3,)))
    except (TypeError, ValueError):
        raise ControllerError(f"{name} [{unit}] must be a number or a 3-vector (X, Y, phi), got {value!r}") from None
    ok = np.isfinite(g) & ((g >= 0.0) if allow_zero else (g > 0.0))
    if not ok.all():
        rule = ">= 0" if allow_zero else "> 0"
        raise ControllerError(f"{name} [{unit}] must be finite and {rule} on every axis, got {g.tolist()}")
    return g


def _limit(value: float) -> float:
    """Validate a per-wheel torque limit [N m]: > 0, ``math.inf`` for none."""
    try:
        limit = float(value)
    except (TypeError, ValueError):
        raise ControllerError(f"torque_limit [N m] must be a number > 0 (math.inf: none), got {value!r}") from None
    if not limit > 0.0:  # also NaN
        raise ControllerError(f"torque_limit [N m] must be > 0 (math.inf: none), got {value!r}")
    return limit


_F8 = np.dtype(np.float64)


def _float_arrays(n: int, arrays: tuple[Vector, ...]) -> bool:
    """``arrays`` (pose, velocity, alpha, wheel speeds, the reference's three) are float64 arrays of the law's shapes.

    What the compiled path takes as they are.
    """
    shapes = ((3,), (3,), (n,), (2 * n,), (3,), (3,), (3,))
    for a, shape in zip(arrays, shapes, strict=True):  # (a loop: every check is a few attribute reads)
        if type(a) is not np.ndarray or a.dtype != _F8 or a.shape != shape:
            return False
    return True

_DIST_CODES = {"paper": _loop_kernels.DIST_PAPER, "min_norm": _loop_kernels.DIST_MIN_NORM,
               "bounded": _loop_kernels.DIST_BOUNDED}


class _TorqueController:
    """Shared input checking, state packing and torque saturation."""

    def __init__(self, model: AsocModel, torque_limit: float) -> None:
        if not isinstance(model, AsocModel):
            raise ControllerError(f"model must be an AsocModel, got {type(model).__name__}")
        self.model = model
        self.n = model.n
        self.torque_limit = _limit(torque_limit)
        self.saturation_count = 0  # wheel torque values clipped to torque_limit so far
        self._x = np.zeros(model.nx)  # state handed to the model (wheel angles unused, left 0)
        self._pose, self._velocity, self._alpha, _ = model.split(self._x)  # views into _x
        self._measured = self._x[: 6 + model.n]  # pose, velocity, alpha (a view)
        self._e = np.empty(3)
        self._edot = np.empty(3)

    def reset(self) -> None:
        """Forget the saturation count (the control laws themselves hold no state)."""
        self.saturation_count = 0

    def _load(self, pose: Vector, velocity: Vector, alpha: Vector, wheel_speeds: Vector, ref: Reference) -> np.ndarray:
        """Check the inputs, fill the state vector and the errors e, edot; return the wheel speeds."""
        omega, pd, vd, _ = self._check_inputs(pose, velocity, alpha, wheel_speeds, ref)
        e = self._e
        np.subtract(self._pose, pd, out=e)  # e = X - X_d (docs/model.md, correction 4)
        e[2] = wrap_angle(e[2])  # heading error wrapped to (-pi, pi]
        np.subtract(self._velocity, vd, out=self._edot)
        return omega

    def _check_inputs(self, pose: Vector, velocity: Vector, alpha: Vector, wheel_speeds: Vector,
                      ref: Reference) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Check the inputs and fill the state vector; return the wheel speeds and the reference arrays."""
        n = self.n
        try:
            self._pose[:] = pose
            self._velocity[:] = velocity
            self._alpha[:] = alpha
            omega = np.asarray(wheel_speeds, dtype=float)
            if omega.shape != (2 * n,):
                raise ValueError(f"shape {omega.shape}")
            pd = np.asarray(ref.position, dtype=float)
            vd = np.asarray(ref.velocity, dtype=float)
            ad = np.asarray(ref.acceleration, dtype=float)
            if pd.shape != (3,) or vd.shape != (3,) or ad.shape != (3,):
                raise ValueError("reference arrays must have shape (3,)")
        except ValueError as exc:
            msg = (
                f"controller inputs must be pose (3,), velocity (3,), alpha ({n},), "
                f"wheel_speeds ({2 * n},) and a Reference of (3,) arrays: {exc}"
            )
            raise ValueError(msg) from None
        if not all_finite(self._measured, omega):  # (pose, velocity and alpha: one view of _x)
            msg = "controller input is not finite (pose, velocity, alpha or wheel speeds)"
            raise ValueError(msg)
        if not all_finite(pd, vd, ad):
            msg = "reference is not finite"
            raise ValueError(msg)
        return omega, pd, vd, ad

    def _saturate(self, tau: np.ndarray) -> np.ndarray:
        if self.torque_limit < math.inf:
            lim = self.torque_limit
            over = np.abs(tau) > lim
            if over.any():
                self.saturation_count += int(np.count_nonzero(over))
                np.clip(tau, -lim, lim, out=tau)
        return tau


class InverseDynamicsController(_TorqueController):
    """Inverse dynamics (computed torque) control, eqs. (32)-(34).

    ``tau = K^-1 (P Xdot + Q a_q)`` (eq. (32)) with
    ``a_q = Xddot_d - K_D edot - K_P e`` (eq. (34)), ``e = X - X_d``. If the
    controller's model is the plant's, the closed loop is ``Xddot = a_q``
    (eq. (33)) and the error obeys ``e'' + K_D e' + K_P e = 0`` (eq. (35)):
    with Table II's ``K_P = 3``, ``K_D = 1`` a damped oscillation,
    ``omega_n = sqrt(3) = 1.73 rad/s``, damping ratio ``1 / (2 sqrt(3)) = 0.29``.
    The torques of eq. (32) are those of ``model.inverse_dynamics`` (eqs. (29)-(31),
    plus the exact model's rotating-frame terms if ``model.variant == "exact"``).

    Parameters
    ----------
    model : AsocModel
        The controller's model of the vehicle (need not be the plant's).
    kp : float or (3,)
        ``K_P`` [1/s^2], per axis (X, Y, phi) or one for all; > 0.
    kd : float or (3,)
        ``K_D`` [1/s], per axis or one for all; >= 0.
    torque_limit : float
        Per-wheel torque limit [N m]; ``math.inf`` (default) for none.
    hold_period : float or None
        Zero-order-hold compensation (default None: off, eq. (32) at the measured
        state). A sampled controller holds its torque for one period ``T`` [s],
        while eq. (32) is exact only at the instant it was evaluated: the
        velocity-dependent terms and the caster headings move during the hold,
        which acts as a delay of about ``T / 2`` (about 1 mm of error on a
        1 m/s, 1 m radius circle at 200 Hz with Table II's soft gains). With
        ``hold_period = T``, eq. (32) is evaluated at the state predicted for
        the middle of the hold, ``x + (T/2) xdot`` (pose and velocity advanced
        with ``a_q``, caster headings with their rates, eq. (2)); the error
        left is second order in ``T``. Pair it with
        ``Trajectory.sample(t, hold=T)``, the reference acceleration averaged
        over the same hold. It costs one more model evaluation per call.
    torque_distribution : {"paper", "min_norm", "bounded"}
        How the torques of eq. (32) are chosen (:mod:`asoc_ugv_control.distribution`):
        eq. (27) (default, the paper's), the minimum-norm torques, or the
        minimum-norm torques within ``torque_limit`` (a QP, no clipping).
    yaw_weight : float
        ``"bounded"`` only: weight [m] of a yaw acceleration error against a
        linear one when the demand is out of reach under the limit.
    """

    def __init__(
        self,
        model: AsocModel,
        kp: float | Sequence[float] = 3.0,
        kd: float | Sequence[float] = 1.0,
        torque_limit: float = math.inf,
        *,
        hold_period: float | None = None,
        torque_distribution: Distribution = "paper",
        yaw_weight: float = YAW_WEIGHT,
    ) -> None:
        super().__init__(model, torque_limit)
        if torque_distribution not in DISTRIBUTIONS:
            raise ControllerError(f"torque_distribution must be one of {DISTRIBUTIONS}, got {torque_distribution!r}")
        yaw_weight = float(yaw_weight)
        if not (math.isfinite(yaw_weight) and yaw_weight > 0.0):
            raise ControllerError(f"yaw_weight [m] must be finite and > 0, got {yaw_weight!r}")
        self._distribution: Distribution = torque_distribution
        self._yaw_weight = yaw_weight
        self._kp = _gain("kp", kp, allow_zero=False, unit="1/s^2")
        self._kd = _gain("kd", kd, allow_zero=True, unit="1/s")
        self._kp.flags.writeable = self._kd.flags.writeable = False
        if hold_period is not None:
            hold_period = float(hold_period)
            if not (math.isfinite(hold_period) and hold_period > 0.0):
                raise ControllerError(f"hold_period [s] must be finite and > 0 (or None), got {hold_period!r}")
        self._hold_period = hold_period
        # the compiled law's arguments and buffers (_loop_kernels._law: the closed-loop batch's own law)
        n, nx = self.n, model.nx
        self._dist_code = _DIST_CODES[torque_distribution]
        self._xc = np.empty(nx)
        self._aq = np.empty(3)
        self._scratch = np.empty(6 + 5 * n)
        self._amat = np.empty((3, 2 * n))
        self._active = np.empty(2 * n, dtype=np.int64)

    # The settings are fixed at construction (a new controller for new gains): read-only.
    @property
    def kp(self) -> np.ndarray:
        """``K_P`` (3,) [1/s^2] per axis X, Y, phi (read-only)."""
        return self._kp

    @property
    def kd(self) -> np.ndarray:
        """``K_D`` (3,) [1/s] per axis X, Y, phi (read-only)."""
        return self._kd

    @property
    def hold_period(self) -> float | None:
        """The zero-order-hold compensation's period [s], None: off."""
        return self._hold_period

    @property
    def torque_distribution(self) -> Distribution:
        """``"paper"``, ``"min_norm"`` or ``"bounded"``."""
        return self._distribution

    @property
    def yaw_weight(self) -> float:
        """``"bounded"`` only: weight [m] of a yaw acceleration error against a linear one."""
        return self._yaw_weight

    def compute(
        self, pose: Vector, velocity: Vector, alpha: Vector, wheel_speeds: Vector, ref: Reference
    ) -> np.ndarray:
        """Wheel torques (2n,) [N m] for the measured state and the reference.

        ``pose`` (3,) inertial, ``velocity`` (3,) inertial frame, ``alpha`` (n,)
        absolute caster headings [rad], ``wheel_speeds`` (2n,) [rad/s] (checked,
        not used: eq. (32) needs only the pose, the body velocity and the caster
        headings). Raises ValueError on non-finite or mis-shaped input.
        """
        m = self.model
        tau = np.empty(2 * self.n)
        if _float_arrays(self.n, (pose, velocity, alpha, wheel_speeds, ref.position, ref.velocity, ref.acceleration)):
            # the checks and the law in one compiled call (the controller node's every tick);
            # anything it refuses goes to the Python checks below, which raise as they always did
            held = _loop_kernels.checked_law(
                pose, velocity, alpha, wheel_speeds, ref.position, ref.velocity, ref.acceleration, self._x,
                self._kp, self._kd, m._prm, m._pts, m._exact, self._dist_code, float(self.torque_limit),
                self._yaw_weight, self._hold_period or 0.0, self._xc, self._aq, tau, self._scratch, self._active,
                self._amat)
            if held >= 0:
                self.saturation_count += held
                return tau
        _, pd, vd, ad = self._check_inputs(pose, velocity, alpha, wheel_speeds, ref)
        # eqs. (34) and (32) (with the hold compensation and the distribution) in one compiled call:
        # the closed-loop batch's law, the same operations in the same order as written out in
        # _loop_kernels._law (tests check it against the steps in numpy)
        self.saturation_count += _loop_kernels._law(
            self._x, pd, vd, ad, self._kp, self._kd, m._prm, m._pts, m._exact, self._dist_code,
            float(self.torque_limit), self._yaw_weight, self._hold_period or 0.0,
            self._xc, self._aq, tau, self._scratch, self._active, self._amat)
        return tau


class KinematicController(_TorqueController):
    """The prior work's kinematic controller with a per-wheel velocity servo (the baseline).

    As on the walker of Yu, Spenko and Dubowsky (2004), which assumed the
    vehicle quasi-static, the controller works on velocities only:

    * commanded body velocity ``Xdot_c = Xdot_d - K (X - X_d)`` (velocity
      feed-forward plus proportional position feedback, heading error wrapped);
    * commanded wheel speeds from the *current* caster headings through eq. (5):
      ``omega_d = A(alpha) G(phi) Xdot_c`` (computed by the controller's
      ``AsocModel.caster_rates`` at the state with velocity ``Xdot_c``);
    * a proportional velocity servo per wheel: ``tau = K_w (omega_d - omega)``.

    With a perfect servo the error would obey ``e' = -K e``; the servo's lag
    is what makes this controller trail the reference whenever it accelerates
    (no acceleration feed-forward, no model of the dynamics).

    Default gains, and why:

    * ``kp = 3`` [1/s]: the same number as Table II's ``K_P``; it is also about
      ``sqrt(3)`` times the inverse-dynamics loop's natural frequency, a
      position loop of comparable stiffness that stays ten times slower than
      the servo below (so the cascade does not interact).
    * ``wheel_gain = 2`` [N m s/rad]: a wheel of the Table II vehicle carries
      an effective inertia of about ``J_w = (m_u + n (m + 2 j_W / r^2)) r^2 / (2n)
      = 0.029 kg m^2`` (the vehicle's mass shared by 2n wheels, plus its own), so
      the velocity loop's time constant is ``J_w / K_w = 14 ms``, well above the
      5 ms control period; at 200 Hz zero-order hold the discrete loop pole is
      ``1 - K_w dt / J_w = 0.65`` (no ringing). Gains above about ``2 J_w / dt =
      11`` would make the sampled servo unstable.

    ``feedforward=True`` adds the controller model's inverse-dynamics torque for
    the reference acceleration, ``model.inverse_dynamics(x, Xddot_d)``, to the
    servo torque: no longer the prior work's law, offered for comparison only.

    Parameters
    ----------
    model : AsocModel
        The controller's model (only its kinematics, eq. (5), unless ``feedforward``).
    kp : float or (3,)
        ``K`` [1/s], per axis or one for all; >= 0.
    wheel_gain : float
        ``K_w`` [N m s/rad]; > 0.
    torque_limit : float
        Per-wheel torque limit [N m]; ``math.inf`` (default) for none.
    feedforward : bool
        Add the model's torque for ``Xddot_d`` (default False, the prior work's law).
    """

    def __init__(
        self,
        model: AsocModel,
        kp: float | Sequence[float] = 3.0,
        wheel_gain: float = 2.0,
        torque_limit: float = math.inf,
        *,
        feedforward: bool = False,
    ) -> None:
        super().__init__(model, torque_limit)
        self.kp = _gain("kp", kp, allow_zero=True, unit="1/s")
        wheel_gain = float(wheel_gain)
        if not (math.isfinite(wheel_gain) and wheel_gain > 0.0):
            raise ControllerError(f"wheel_gain [N m s/rad] must be finite and > 0, got {wheel_gain!r}")
        self.wheel_gain = wheel_gain
        self.feedforward = bool(feedforward)
        self._vc = np.empty(3)

    def commanded_velocity(self) -> np.ndarray:
        """``Xdot_c`` (3,) [m/s, m/s, rad/s] of the last :meth:`compute`."""
        return self._vc.copy()

    def compute(
        self, pose: Vector, velocity: Vector, alpha: Vector, wheel_speeds: Vector, ref: Reference
    ) -> np.ndarray:
        """Wheel torques (2n,) [N m] for the measured state and the reference (same inputs as the ID controller)."""
        omega = self._load(pose, velocity, alpha, wheel_speeds, ref)
        x = self._x
        vc = self._vc
        np.multiply(self.kp, self._e, out=vc)
        np.subtract(ref.velocity, vc, out=vc)  # Xdot_c = Xdot_d - K e
        ff = self.model.inverse_dynamics(x, ref.acceleration) if self.feedforward else None
        self._velocity[:] = vc
        _, omega_d = self.model.caster_rates(x)  # eq. (5): omega_d = A G Xdot_c
        tau = omega_d
        tau -= omega
        tau *= self.wheel_gain
        if ff is not None:
            tau += ff
        return self._saturate(tau)
