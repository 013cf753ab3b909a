"""Many vehicles in one simulator, without ROS: each vehicle's state, command rules and wheel odometry.

The simulator node (:mod:`asoc_ugv_sim.simulator_node`) is a thin shell around a
:class:`Fleet`: one :class:`VehicleSlot` per namespace of its ``vehicles`` parameter (one slot
at the root by default), all on the same :class:`~asoc_ugv_sim.model.AsocModel` (the vehicles
share the ``vehicle.*`` parameters) and the same step counter, so that one ``/clock`` serves
them all. The vehicles do not interact: there is no contact between them (they may drive
through each other).

Each slot holds what a single-vehicle simulator holds: the state ``x`` (advanced in place, so
the :meth:`AsocModel.split <asoc_ugv_sim.model.AsocModel.split>` views stay valid), the
:class:`~asoc_ugv_sim.command_gate.CommandGate` and
:class:`~asoc_ugv_sim.command_gate.CommandTimeout` of its commands, its
:class:`~asoc_ugv_sim.wheel_odometry.WheelOdometry`, the torque applied in the last step and
its reset count. A physics step clamps the torque to the motor envelope at the step's wheel
speeds and integrates RK4 in one compiled call (:func:`_advance`, the same kernels as
``CommandGate.limit_step`` then ``AsocModel.step``, bit for bit); the wheel odometry is then
fed step by step from the increments the kernel recorded.

Lock-step: :meth:`Fleet.lockstep_command` stores each vehicle's command for the period; once
every vehicle has one, the caller runs :meth:`Fleet.run_period` (every vehicle for
``substeps`` physics steps) and publishes the new states. With one vehicle every command
runs a period at once, as before.

Example::

    fleet = Fleet(model, ("robot1", "robot2"), [(0, 0, 0), (0, 2, 0)], dt=1e-3, swivel=0.0,
                  motor=MotorSettings(10.0, 75.0, 250.0, 2.0, 1.0), substeps=5)
    ready = fleet.lockstep_command(0, tau0)   # False: robot2 has not answered yet
    ready = fleet.lockstep_command(1, tau1)   # True
    fleet.run_period()                        # both vehicles, 5 physics steps
"""

from __future__ import annotations

import array
import dataclasses
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import _kernels
from .actuators import _clamp
from .command_gate import CommandGate, CommandTimeout
from .model import AsocModel
from .params import ParameterError
from .sensors import OdometrySensor, SensorConfig

__all__ = ["Fleet", "MotorSettings", "VehicleSlot", "fleet_poses", "vehicle_namespaces"]

# A ROS name token: letters, digits and underscores, not starting with a digit.
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def vehicle_namespaces(names: Sequence[str]) -> tuple[str, ...]:
    """Check the ``vehicles`` parameter and return its namespaces without leading or trailing '/'.

    An empty list is one vehicle at the root (``("",)``). ``robot1`` and ``/robot1`` are the
    same vehicle; a namespace may have several tokens (``fleet/robot1``).

    Raises
    ------
    ParameterError
        A name that is not a ROS namespace, or a name given twice.
    """
    if not names:
        return ("",)
    out = []
    for raw in names:
        name = raw.strip("/")
        if not all(_TOKEN.fullmatch(token) for token in name.split("/")):
            raise ParameterError(f"vehicles: {raw!r} is not a namespace (tokens of letters, digits and '_', "
                                 "not starting with a digit, joined by '/')")
        if name in out:
            raise ParameterError(f"vehicles: {raw!r} is given twice")
        out.append(name)
    return tuple(out)


def fleet_poses(flat: Sequence[float], count: int, default: tuple[float, float, float],
                ) -> list[tuple[float, float, float]]:
    """Return the initial pose (X [m], Y [m], yaw [rad]) of each of ``count`` vehicles.

    ``flat`` is the ``initial_poses`` parameter, ``x0, y0, yaw0, x1, y1, yaw1, ...``; empty:
    every vehicle at ``default`` (``initial_x``, ``initial_y``, ``initial_yaw``).

    Raises
    ------
    ParameterError
        Not three values per vehicle, or a value that is not finite.
    """
    if not flat:
        return [default] * count
    if len(flat) != 3 * count:
        raise ParameterError(f"initial_poses: expected 3 values (x [m], y [m], yaw [rad]) for each of the {count} "
                             f"vehicles, {3 * count} in all, got {len(flat)}")
    if not all(math.isfinite(v) for v in flat):
        raise ParameterError(f"initial_poses: every value must be finite, got {list(flat)!r}")
    return [(float(flat[3 * i]), float(flat[3 * i + 1]), float(flat[3 * i + 2])) for i in range(count)]


@dataclass(frozen=True)
class MotorSettings:
    """The command rules every vehicle gets (the simulator's parameters of the same names)."""

    torque_limit: float  # [N m] stall torque (math.inf: none)
    wheel_speed_limit: float  # [rad/s] no-load speed (math.inf: none)
    timeout_steps: float  # command_timeout in physics steps
    brake_torque: float  # [N m]
    brake_gain: float  # [N m s/rad]


@njit(cache=True, nogil=True)
def _advance(x, tau, steps, dt, prm, pts, exact, work, motor, scratch, limited, sw0, sw1, dtheta):  # noqa: ANN001, ANN202, PLR0917 (numba kernel: untyped positional arrays)
    """Run ``steps`` physics steps of state ``x`` under the command ``tau`` held, each clamped to the motors.

    At each step: the wheel speeds of the state (``forward`` at zero torque, eqs. (1)-(5)),
    ``tau`` clamped to the envelope at those speeds into ``limited`` (if ``motor[2]`` is set;
    else ``tau`` as it is), one RK4 step; the swivel angles ``alpha_i - phi`` before and after
    the step go to rows ``s`` of ``sw0`` and ``sw1``, the wheel angle increments to ``dtheta[s]``
    (for the wheel odometry). ``motor`` is (stall torque, no-load speed, speed dependent);
    ``scratch`` (4, 2n) holds the zero torque, the acceleration, alpha_dot and omega.
    """
    n = pts.shape[0]
    zero = scratch[0]
    acc = scratch[1, :3]
    alpha_dot = scratch[2, :n]
    omega = scratch[3]
    for s in range(steps):
        if motor[2] != 0.0:
            _kernels.forward(x[2], x[3:6], x[6 : 6 + n], zero, prm, pts, exact, acc, alpha_dot, omega)
            _clamp(tau, omega, motor[0], motor[1], limited)
        else:
            limited[:] = tau
        phi = x[2]
        for i in range(n):
            sw0[s, i] = x[6 + i] - phi
        for j in range(2 * n):
            dtheta[s, j] = x[6 + n + j]
        _kernels.rk4_steps(x, limited, dt, 1, prm, pts, exact, work)
        phi = x[2]
        for i in range(n):
            sw1[s, i] = x[6 + i] - phi
        for j in range(2 * n):
            dtheta[s, j] = x[6 + n + j] - dtheta[s, j]


class VehicleSlot:
    """One vehicle of the fleet: state, command rules, wheel odometry (see the module docstring).

    Parameters
    ----------
    model : AsocModel
        The vehicle model (shared by the fleet; its scratch buffers are not used here).
    name : str
        Namespace of the vehicle, '' for the root.
    pose : tuple of float
        Initial and reset pose X [m], Y [m], yaw [rad].
    swivel : float
        Initial and reset swivel angle ``alpha_i - phi`` of every caster [rad].
    motor : MotorSettings
        The command rules.
    dt : float
        Physics step [s].
    max_substeps : int
        Most physics steps of one call of :meth:`advance`.

    Attributes
    ----------
    x0, x : numpy.ndarray
        (6 + 3n,) initial and current state; ``x`` is only written in place.
    state : tuple of numpy.ndarray
        ``model.split(x)``: pose, velocity, alpha, wheel angles (views).
    applied : numpy.ndarray
        (2n,) torque applied in the last physics step [N m] (zeros after a reset).
    resets : int
        Resets since the start.
    """

    def __init__(self, model: AsocModel, name: str, pose: tuple[float, float, float], *, swivel: float,
                 motor: MotorSettings, dt: float, max_substeps: int = 1, sensors: SensorConfig | None = None) -> None:
        n = model.n
        self.model = model
        self.name = name
        self.pose0 = pose
        self.dt = dt  # [s]
        self.x0 = model.initial_state(pose=pose, caster_headings=pose[2] + swivel)
        self.x = self.x0.copy()
        self.state = model.split(self.x)
        self.gate = CommandGate(2 * n, motor.torque_limit, motor.wheel_speed_limit)
        self.timeout = CommandTimeout(2 * n, motor.timeout_steps, motor.brake_torque, motor.brake_gain)
        # The wheel odometry as the sensors give it (ideal by default), on simulated time t = k dt.
        self._odometry = OdometrySensor(model.params, sensors)
        self._odometry.reset(self.state[0], 0)
        self._odometry_due = (0, 0)  # (steps, k0) of the last advance not yet given to the odometry
        self._zero = np.zeros(2 * n)
        self.applied = self._zero
        self.resets = 0
        self.pending = False  # lock-step: a command for the current period has come
        self._tau = self._zero  # lock-step: the torque of the current period
        # kernel buffers
        self._work = np.empty((6, model.nx))
        self._scratch = np.zeros((4, 2 * n))
        self._limited = np.zeros(2 * n)
        self._motor = np.array([motor.torque_limit, motor.wheel_speed_limit,
                                1.0 if self.gate.motor.speed_dependent else 0.0])
        self._sw0 = np.empty((max_substeps, n))
        self._sw1 = np.empty((max_substeps, n))
        self._dtheta = np.empty((max_substeps, 2 * n))
        # the joint values and rates of the state (and applied torque) whose bytes are _joints_key
        self._joints_key = b""
        self._jv, self._alpha_dot, self._omega = np.zeros(9 * n), np.zeros(n), np.zeros(2 * n)
        self._jv_view, *rates = (a.view() for a in (self._jv, self._alpha_dot, self._omega))
        self._rates = (rates[0], rates[1])
        for view in (self._jv_view, *self._rates):
            view.flags.writeable = False

    def advance(self, tau: np.ndarray, steps: int = 1, k0: int = 0) -> None:
        """Run ``steps`` physics steps from step ``k0`` under ``tau`` (2n,) [N m] held, clamped to the motors.

        The wheel odometry is updated after every step (at its simulated time); :attr:`applied` is
        the last step's torque.
        """
        m = self.model
        self._settle_odometry()  # (the kernel overwrites the increments of the last advance)
        _advance(self.x, tau, steps, self.dt, m._prm, m._pts, m._exact, self._work, self._motor, self._scratch,
                 self._limited, self._sw0, self._sw1, self._dtheta)
        self._odometry_due = (steps, k0)
        self.applied = self._limited

    @property
    def odometry(self) -> OdometrySensor:
        """The wheel odometry as the sensors give it, up to the current state.

        It takes the wheel increments of :meth:`advance` when first read after it, not in
        :meth:`advance` itself: in lock-step the state topics go out first and the odometry's
        Python work per physics step runs while the controllers compute (the same updates,
        with the same times: bit for bit the same estimate).
        """
        self._settle_odometry()
        return self._odometry

    def _settle_odometry(self) -> None:
        steps, k0 = self._odometry_due
        if steps:
            self._odometry_due = (0, 0)
            self._odometry.update_steps(self._dtheta[:steps], self._sw0[:steps], self._sw1[:steps], self.dt,
                                        lambda s: self.step_ns(k0 + s + 1))

    def step_ns(self, k: int) -> int:
        """Simulated time [ns] of step ``k`` (the wheel odometry sensors' clock)."""
        return round(k * self.dt * 1e9)

    def _joint_state(self) -> None:
        """Compute the joint values and the rates of the current state (once per state and applied torque).

        A lock-step period needs them twice at the same state: the published joint states, then
        the check of the command that answers them.
        """
        key = self._state_key()
        if key != self._joints_key:
            m = self.model
            _kernels.state_joints(self.x, self.applied, m._prm, m._pts, self._jv, self._alpha_dot, self._omega)
            self._joints_key = key

    def write_state_messages(self, joints: tuple[np.ndarray, np.ndarray], odom: tuple[np.ndarray, np.ndarray]) -> None:
        """Write the current state's /joint_states and /odom values into their templates' ``fields``.

        The values of :meth:`joint_values` and of the ground-truth odometry (X, Y, the yaw
        quaternion's z and w, the body twist), in one compiled call
        (:func:`~asoc_ugv_sim._kernels.state_messages`); the rates are kept for :meth:`rates`.
        """
        m = self.model
        _kernels.state_messages(self.x, self.applied, m._prm, m._pts, self._jv, self._alpha_dot, self._omega,
                                joints[0], joints[1], odom[0], odom[1])
        self._joints_key = self._state_key()

    def _state_key(self) -> bytes:
        """The bytes of the state and applied torque the joint values and rates are of."""
        return self.x.tobytes() + self.applied.tobytes()

    def rates(self) -> tuple[np.ndarray, np.ndarray]:
        """(alpha_dot (n,) [rad/s], wheel speeds (2n,) [rad/s]) of the current state, eqs. (1)-(5).

        Read-only views, valid until the state changes.
        """
        self._joint_state()
        return self._rates

    def joint_values(self) -> np.ndarray:
        """The /joint_states values (9n,) of the current state (``_kernels.state_joints``), read-only.

        Valid until the state changes.
        """
        self._joint_state()
        return self._jv_view

    def wheel_speeds(self) -> np.ndarray:
        """Wheel speeds (2n,) [rad/s] of the current state, eqs. (1)-(5) (read-only)."""
        return self.rates()[1]

    def command_for_step(self, k: int) -> tuple[np.ndarray, bool]:
        """Choose the torque of the step starting at step ``k`` (wall/sim): the command, or the brake once stale.

        Returns the torque (not yet clamped to the motors: :meth:`advance` does) and whether
        the command went stale at this step (a new timeout, to be warned about).
        """
        timeouts = self.timeout.timeouts
        tau = self.timeout.torque(k, self.gate.tau, self.wheel_speeds)
        return tau, self.timeout.timeouts != timeouts

    def check(self, data: array.array | np.ndarray | Sequence[float]) -> str | None:
        """Check a command at the wheel speeds now (:meth:`CommandGate.check`); None if accepted."""
        return self.gate.check(data, self.wheel_speeds())

    def reset(self, k: int = 0) -> None:
        """Back to the initial state at rest at step ``k``; the command in force is dropped (zero torque)."""
        np.copyto(self.x, self.x0)
        self._settle_odometry()
        self._odometry.reset(self.state[0], self.step_ns(k))
        self.applied = self._zero
        self.timeout.forget()
        self.resets += 1

    def set_period_command(self, tau: np.ndarray | None) -> None:
        """Lock-step: the torque of the coming period (None: a rejected command, zero torque)."""
        self._tau = self._zero if tau is None else tau
        self.pending = True

    def run_period(self, substeps: int, k0: int = 0) -> None:
        """Lock-step: run the period's command for ``substeps`` physics steps from step ``k0``; then wait."""
        self.advance(self._tau, substeps, k0)
        self.pending = False


def _seeded(sensors: SensorConfig | None, index: int) -> SensorConfig | None:
    """Vehicle ``index``'s sensor settings: the fleet's, with ``sensor_seed + index`` (vehicle 0 keeps the seed)."""
    if sensors is None or index == 0:
        return sensors
    return dataclasses.replace(sensors, sensor_seed=sensors.sensor_seed + index)


class Fleet:
    """The vehicles of one simulator on one model and one step counter (see the module docstring).

    Parameters
    ----------
    model : AsocModel
        Shared by every vehicle.
    names : sequence of str
        Namespaces (:func:`vehicle_namespaces`), one slot each, in this order.
    dt : float
        Physics step [s].
    poses : sequence of tuple
        Initial pose of each vehicle (:func:`fleet_poses`).
    swivel : float
        Initial swivel angle of every caster [rad].
    motor : MotorSettings
        Command rules of every vehicle.
    substeps : int
        Physics steps per lock-step period.
    """

    def __init__(self, model: AsocModel, names: Sequence[str], poses: Sequence[tuple[float, float, float]], *,
                 dt: float, swivel: float, motor: MotorSettings, substeps: int = 1,
                 sensors: SensorConfig | None = None) -> None:
        self.model = model
        self.dt = dt  # [s]
        self.substeps = substeps
        # Each vehicle's sensors draw from their own seed (sensor_seed + index): no two share the noise.
        self.slots = [VehicleSlot(model, name, pose, swivel=swivel, motor=motor, dt=dt, max_substeps=max(1, substeps),
                                  sensors=_seeded(sensors, i))
                      for i, (name, pose) in enumerate(zip(names, poses, strict=True))]
        self.k = 0  # physics steps since the start; t = k dt
        self.periods = 0  # lock-step periods run
        # Load the compiled kernels now (numba: seconds on first use), not at the first command.
        scratch = VehicleSlot(model, "", (0.0, 0.0, 0.0), swivel=0.0, motor=motor, dt=dt)
        scratch.advance(scratch.applied)
        scratch.advance(scratch.applied)  # (the second takes the first's wheel increments: the odometry's kernel)
        scratch.gate.motor.clamp(scratch.applied, scratch.applied)
        model.caster_rates(scratch.x)

    def __len__(self) -> int:
        return len(self.slots)

    @property
    def sim_time(self) -> float:
        """Simulated time [s] of the current states."""
        return self.k * self.dt

    def step_all(self, on_timeout: Callable[[VehicleSlot], None] | None = None) -> None:
        """Wall/sim: one physics step of every vehicle with its chosen torque (command or brake)."""
        for slot in self.slots:
            tau, timed_out = slot.command_for_step(self.k)
            if timed_out and on_timeout is not None:
                on_timeout(slot)
            slot.advance(tau, 1, self.k)
        self.k += 1

    def lockstep_command(self, index: int, tau: np.ndarray | None) -> bool:
        """Store vehicle ``index``'s command for the period (None: rejected); True once every vehicle has one.

        A second command of the same vehicle in one period replaces the first.
        """
        self.slots[index].set_period_command(tau)
        return all(slot.pending for slot in self.slots)

    def run_period(self) -> None:
        """Lock-step: every vehicle runs its command for ``substeps`` physics steps; time moves on by one period."""
        for slot in self.slots:
            slot.run_period(self.substeps, self.k)
        self.k += self.substeps
        self.periods += 1

    def waiting(self) -> list[VehicleSlot]:
        """Lock-step: the vehicles whose command for the current period has not come yet."""
        return [slot for slot in self.slots if not slot.pending]
