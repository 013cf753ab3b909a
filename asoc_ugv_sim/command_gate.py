"""What the simulator does with the wheel torque commands it receives, without ROS.

* :class:`CommandGate` checks each command (length, finiteness), clamps it to the
  motors' stall torque and keeps the last accepted one; it counts the values beyond the
  motors' torque-speed envelope (:class:`~asoc_ugv_sim.actuators.MotorLimits`) at the wheel
  speeds of its arrival, and :meth:`CommandGate.limit_step` applies that envelope at every
  physics step (the speeds change while a command is held);
* :class:`CommandTimeout` chooses the torque of each physics step: the last
  accepted command while it is fresh, else the motor drivers' brake
  (:func:`brake_torques`), as real drivers do when their command stream stops.

The simulator node passes ``msg.data`` of the std_msgs/Float64MultiArray it
receives and the step counter; everything here is numpy and plain numbers.

Example::

    gate = CommandGate(n_torques=8, limit=10.0, no_load_speed=75.0)
    why = gate.check(msg.data, omega)   # None: accepted into gate.tau
    timeout = CommandTimeout(8, timeout_steps=250, brake_torque=2.0, brake_gain=1.0)
    if why is None:
        timeout.arrived(k)
    tau = gate.limit_step(timeout.torque(k, gate.tau, wheel_speeds=lambda: omega), omega)
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Sequence

import numpy as np
from numba import njit

from .actuators import MotorLimits

__all__ = ["BRAKE_HOLD_SPEED", "CommandGate", "CommandTimeout", "brake_torques"]

BRAKE_HOLD_SPEED = 1e-3  # [rad/s] wheel speed below which a braked wheel counts as stopped


class CommandGate:
    """Checks of incoming torque commands: length, finiteness, clamping; counts what it refused or changed.

    Parameters
    ----------
    n_torques : int
        Expected length of a command, 2n for n casters.
    limit : float
        Stall torque of the motors [N m], > 0 (``math.inf``: none): values beyond +-limit are clamped.
    no_load_speed : float
        No-load wheel speed of the motors [rad/s], > 0 (``math.inf``, the default: the limit
        does not depend on the speed).

    Attributes
    ----------
    tau : numpy.ndarray
        (n_torques,) the last accepted command [N m], clamped; zeros before the first.
    accepted, rejected_length, rejected_nonfinite : int
        Commands accepted, rejected for their length, rejected for a NaN or an infinity.
    clamped_values, clamped_messages : int
        Values beyond the envelope at arrival, and accepted commands that had at least one.
    last_clamped : bool
        The last accepted command had values clamped.
    """

    def __init__(self, n_torques: int, limit: float, no_load_speed: float = math.inf) -> None:
        self.n = n_torques
        self.limit = limit  # [N m], stall torque
        self.motor = MotorLimits(limit, no_load_speed)
        self._limited = np.zeros(n_torques)  # the torque of the current physics step [N m]
        self.tau = np.zeros(n_torques)  # last accepted command [N m], clamped
        self._no_speed = np.zeros(n_torques)  # (check without wheel speeds: the stall torque bounds every value)
        self.accepted = 0
        self.rejected_length = 0
        self.rejected_nonfinite = 0
        self.clamped_values = 0
        self.clamped_messages = 0
        self.last_clamped = False  # the last accepted command had values clamped

    def check(self, data: array.array | np.ndarray | Sequence[float], wheel_speeds: np.ndarray | None = None,
              ) -> str | None:
        """Accept ``data`` into :attr:`tau` and return None, or return why it is rejected.

        Parameters
        ----------
        data : array.array or array_like
            The torques [N m]; an ``array.array('d')`` (what rclpy gives as ``msg.data``)
            is read without a copy.
        wheel_speeds : numpy.ndarray, optional
            (n_torques,) wheel speeds [rad/s] now: values beyond the envelope at these speeds
            are counted as clamped (None: beyond the stall torque).

        Returns
        -------
        str or None
            None if accepted (clamped if need be), else the reason; a rejected command
            leaves :attr:`tau` as it was.
        """
        values = (np.frombuffer(data, dtype=np.float64) if isinstance(data, (array.array, bytes))
                  else np.asarray(data, float))
        if values.shape != (self.n,):
            self.rejected_length += 1
            return f"expected {self.n} torques, got {values.size}"
        omega = self._no_speed if wheel_speeds is None else np.ascontiguousarray(wheel_speeds, dtype=float)
        no_load = self.motor.no_load_speed if wheel_speeds is not None else math.inf
        over = int(_count_over(values, omega, float(self.limit), float(no_load), self.tau))
        if over < 0:  # (tau is left as it was)
            self.rejected_nonfinite += 1
            bad = -1 - over
            return f"torque {bad} is {float(values[bad])!r}"
        self.last_clamped = over > 0
        if over:
            self.clamped_values += over
            self.clamped_messages += 1
        self.accepted += 1
        return None

    def limit_step(self, tau: np.ndarray, wheel_speeds: Callable[[], np.ndarray] | np.ndarray) -> np.ndarray:
        """Return the torque (n_torques,) [N m] the motors deliver for one physics step: ``tau`` within the envelope.

        ``wheel_speeds`` (the speeds now [rad/s], or a callable returning them) is only read
        when the envelope depends on the speed; otherwise ``tau`` itself is returned (it is
        already within the stall torque). The result is a buffer of the gate, valid until
        the next call.
        """
        if not self.motor.speed_dependent:
            return tau
        omega = wheel_speeds() if callable(wheel_speeds) else wheel_speeds
        return self.motor.clamp(tau, omega, out=self._limited)

    @property
    def rejected(self) -> int:
        """Commands rejected so far, for either reason."""
        return self.rejected_length + self.rejected_nonfinite


@njit(cache=True, nogil=True)
def _count_over(values: np.ndarray, omega: np.ndarray, stall: float, no_load: float, tau: np.ndarray) -> int:
    """:meth:`CommandGate.check` compiled (~1 us against ~40 us in numpy, at every lock-step period).

    Returns ``-1 - i`` for the first non-finite value ``i`` (``tau`` untouched), else the
    number of values beyond the envelope (:meth:`MotorLimits.bounds` at the speeds ``omega``;
    ``no_load = inf``: the stall torque) with ``tau`` set to ``values`` clipped to the stall torque.
    """
    for i in range(values.shape[0]):
        if not math.isfinite(values[i]):
            return -1 - i
    over = 0
    for i in range(values.shape[0]):
        v = values[i]
        bound = stall
        if v * omega[i] > 0.0 and no_load < math.inf:  # driving: the torque falls linearly with speed
            fraction = 1.0 - abs(omega[i]) / no_load
            bound = stall * fraction if fraction > 0.0 else 0.0
        if abs(v) > bound:
            over += 1
        tau[i] = min(max(v, -stall), stall)
    return over


def brake_torques(wheel_speeds: np.ndarray, gain: float, limit: float) -> np.ndarray:
    """Brake as the motor drivers do: ``-gain * omega`` clipped to ``+-limit``, zero for a stopped wheel.

    Parameters
    ----------
    wheel_speeds : numpy.ndarray
        (2n,) wheel speeds omega [rad/s]; overwritten with the result (pass a copy to keep it).
    gain : float
        Brake torque per wheel speed [N m s/rad], > 0.
    limit : float
        Most brake torque of a wheel [N m], > 0.

    Returns
    -------
    numpy.ndarray
        ``wheel_speeds``, now the brake torques (2n,) [N m]. A wheel slower than
        :data:`BRAKE_HOLD_SPEED` gets exactly 0 (the brake holds it), so the torque
        fades to zero with the vehicle.
    """
    omega = wheel_speeds
    omega[np.abs(omega) < BRAKE_HOLD_SPEED] = 0.0  # stopped: the brake holds, no torque
    omega *= -gain
    return np.clip(omega, -limit, limit, out=omega)


class CommandTimeout:
    """The torque of each physics step: the last command while it is fresh, else the brake.

    A command counts from the physics step at which it arrived; at ``timeout_steps``
    steps after that it is dropped and the simulated motor drivers brake, as real
    drivers do when their command stream stops (the ideal no-slip vehicle has no
    friction: with zero torque it would coast on for ever). ``brake_torque = 0`` coasts.

    Parameters
    ----------
    n_torques : int
        Length of a command, 2n for n casters.
    timeout_steps : float
        Command timeout in physics steps (``command_timeout * physics_rate``).
    brake_torque : float
        Most brake torque of a wheel [N m], >= 0 (0: coast with zero torque).
    brake_gain : float
        Brake torque per wheel speed [N m s/rad], > 0.

    Attributes
    ----------
    timed_out : bool
        The last step chosen had no fresh command (True before the first command).
    timeouts : int
        Times a command went stale (a reset or the start are not counted).
    """

    def __init__(self, n_torques: int, timeout_steps: float, brake_torque: float, brake_gain: float) -> None:
        self.timeout_steps = timeout_steps  # [steps]
        self.brake_torque = brake_torque  # [N m]
        self.brake_gain = brake_gain  # [N m s/rad]
        self._zero = np.zeros(n_torques)
        self._cmd_k: int | None = None  # step at which the last accepted command arrived
        self.timed_out = True
        self.timeouts = 0

    def arrived(self, k: int) -> None:
        """Note a command accepted at step ``k``: it holds from step ``k`` on."""
        self._cmd_k = k

    def forget(self) -> None:
        """Drop the command without counting a timeout (a reset): zero torque or the brake from now on."""
        self._cmd_k = None

    def torque(self, k: int, command: np.ndarray, wheel_speeds: Callable[[], np.ndarray]) -> np.ndarray:
        """Choose the torque (2n,) [N m] for the step starting at step ``k``.

        Parameters
        ----------
        k : int
            The step counter.
        command : numpy.ndarray
            (2n,) the last accepted command [N m] (returned itself, not a copy, while fresh).
        wheel_speeds : callable
            Returns the wheel speeds (2n,) [rad/s] now (not written to); called only to brake.

        Returns
        -------
        numpy.ndarray
            ``command``, or zeros (coasting), or new brake torques.
        """
        if self._cmd_k is not None and k - self._cmd_k < self.timeout_steps:
            self.timed_out = False
            return command
        if not self.timed_out and self._cmd_k is not None:
            self.timeouts += 1
        self.timed_out = True
        if self.brake_torque <= 0.0:
            return self._zero
        return brake_torques(np.array(wheel_speeds(), dtype=float), self.brake_gain, self.brake_torque)
