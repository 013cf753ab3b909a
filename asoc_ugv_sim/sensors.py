"""Wheel odometry sensors that drift like real ones: encoders, radius errors, slip, rate and latency.

ROS-free (numpy in, numpy out), seeded. On the simulated no-slip vehicle the wheel
odometry of :class:`~asoc_ugv_sim.wheel_odometry.WheelOdometry` is exact up to its
integration error; a real vehicle's is not. :class:`WheelEncoders` turns the true
wheel angle increments of a physics step into what the odometry sees, in this order,
per wheel ``j`` over a step of ``dt`` [s] with true increment ``dtheta_j`` [rad]:

1. **Wheel radius error** ``e_j`` (``wheel_radius_error``, relative): the odometry's
   nominal radius ``r`` is ``(1 + e_j)`` times the wheel's true rolling radius, so it
   counts ``(1 + e_j) dtheta_j`` of rolling. With the same ``e`` on every wheel, the
   dead-reckoned distance of a straight line is ``(1 + e)`` times the true one: an
   error of ``e`` per unit distance. The errors are given per wheel (2n values) or
   drawn per wheel, normal with sd ``wheel_radius_error_sd``, from ``sensor_seed``.
2. **Slip noise** ``sigma`` (``wheel_slip_noise`` [1/sqrt(s)], relative to the wheel
   speed): ``+ sigma |dtheta_j| / sqrt(dt) xi`` with ``xi ~ N(0, 1)`` independent per
   wheel and step, i.e. ``sigma |omega_j| dW`` with ``W`` a Wiener process. At a
   constant wheel speed ``omega`` the angle error is a random walk of variance
   ``sigma^2 omega^2 t``, whatever the step; a wheel at rest does not slip.
3. **Encoder resolution** ``N`` (``encoder_counts_per_rev``, 0: ideal): the wheel
   angle so accumulated is read as a whole number of counts of ``2 pi / N`` [rad]
   (rounded to the nearest count), so the angle read is within half a count of it
   at every step and the increments fed to the odometry are whole counts.

:class:`OdometryOutput` then samples the odometry's estimate at ``wheel_odom_rate``
[Hz] (0: at every state the simulator publishes) and delivers each sample
``wheel_odom_latency`` [s] after its measurement time, stamped with that time (a
message's stamp says when it was measured; it arrives late). With a rate, the
sample's velocity is the mean over the sample period, as an encoder-differencing
odometry at that rate reports it.

Everything is off by default (:class:`SensorConfig`, all zero): ``/wheel_odom`` is
then bit-identical to the ideal odometry. The paper's study is of control on the
ground truth (``/odom``); a default noise would change a published topic for every
existing user and test, and any default value would be an invented vehicle. Noise
is seeded, so a deterministic (lock-step) run stays bit-reproducible with it on.

Example::

    cfg = SensorConfig(encoder_counts_per_rev=4096, wheel_radius_error_sd=0.005, wheel_slip_noise=0.02)
    odo = OdometrySensor(VehicleParams.table2(), cfg)
    odo.reset((0.0, 0.0, 0.0))
    odo.update(dtheta, swivel0, swivel1, dt=1e-3)   # every physics step, true increments
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from .params import ParameterError, VehicleParams
from .wheel_odometry import WheelOdometry

__all__ = [
    "OdometryOutput",
    "OdometrySample",
    "OdometrySensor",
    "SensorConfig",
    "WheelEncoders",
    "dead_reckoning",
    "draw_radius_errors",
]

_MAX_RADIUS_ERROR = 0.5  # relative; beyond it the "radius error" is a different wheel
_MAX_PENDING = 1_000_000  # samples waiting for delivery: a bound, not a limit in use (10 s at 100 kHz)


@dataclass(frozen=True)
class SensorConfig:
    """Wheel odometry sensor settings (see the module docstring); all zero: ideal sensors.

    Raises :class:`~asoc_ugv_sim.params.ParameterError` on a bad value, naming it.
    """

    encoder_counts_per_rev: int = 0  # [counts/rev], 0: ideal (no quantisation)
    wheel_radius_error: tuple[float, ...] = field(default=())  # per wheel, relative; () none, else 2n values
    wheel_radius_error_sd: float = 0.0  # [1] sd of a per-wheel normal draw (used if wheel_radius_error is empty)
    wheel_slip_noise: float = 0.0  # [1/sqrt(s)] relative sd of the wheel angle error per sqrt(s)
    wheel_odom_rate: float = 0.0  # [Hz], 0: a sample at every published state
    wheel_odom_latency: float = 0.0  # [s] from measurement to delivery
    sensor_seed: int = 0  # seed of the radius draws and the slip noise

    def __post_init__(self) -> None:
        object.__setattr__(self, "wheel_radius_error", tuple(float(e) for e in self.wheel_radius_error))
        for name in ("encoder_counts_per_rev", "sensor_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ParameterError(f"{name}: must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        for j, e in enumerate(self.wheel_radius_error):
            if not (math.isfinite(e) and abs(e) < _MAX_RADIUS_ERROR):
                raise ParameterError(f"wheel_radius_error[{j}]: must be finite, |e| < {_MAX_RADIUS_ERROR}, got {e!r}")
        for name in ("wheel_radius_error_sd", "wheel_slip_noise", "wheel_odom_rate", "wheel_odom_latency"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(f"{name}: must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        if self.wheel_radius_error_sd >= _MAX_RADIUS_ERROR / 3.0:
            raise ParameterError(f"wheel_radius_error_sd: must be < {_MAX_RADIUS_ERROR / 3.0:g}, "
                                 f"got {self.wheel_radius_error_sd!r}")

    @property
    def ideal_encoders(self) -> bool:
        """Whether the increments reach the odometry unchanged (no radius error, slip or quantisation)."""
        return (self.encoder_counts_per_rev == 0 and not any(self.wheel_radius_error)
                and self.wheel_radius_error_sd == 0.0 and self.wheel_slip_noise == 0.0)

    def radius_errors(self, n_wheels: int) -> np.ndarray:
        """The per-wheel relative radius errors (n_wheels,): the given ones, else drawn from the seed."""
        if self.wheel_radius_error:
            if len(self.wheel_radius_error) != n_wheels:
                raise ParameterError(f"wheel_radius_error: must have one value per wheel ({n_wheels}), "
                                     f"got {len(self.wheel_radius_error)}")
            return np.array(self.wheel_radius_error)
        return draw_radius_errors(self.wheel_radius_error_sd, n_wheels, self.sensor_seed)


def _streams(seed: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """Independent seed streams (radius draws, slip noise): turning slip on leaves the radius draws alone."""
    radius, noise = np.random.SeedSequence(seed).spawn(2)
    return radius, noise


def draw_radius_errors(sd: float, n_wheels: int, seed: int) -> np.ndarray:
    """Per-wheel relative radius errors (n_wheels,), normal with sd ``sd``, clipped to +-3 sd; zeros if sd is 0."""
    if sd == 0.0:
        return np.zeros(n_wheels)
    rng = np.random.default_rng(_streams(seed)[0])
    return np.clip(rng.normal(0.0, sd, n_wheels), -3.0 * sd, 3.0 * sd)


class WheelEncoders:
    """True wheel angle increments in, measured ones out (radius error, slip noise, quantisation).

    Parameters
    ----------
    radius_error : numpy.ndarray
        (m,) relative radius error of each wheel (the odometry counts ``(1 + e) dtheta``).
    counts_per_rev : int
        Encoder counts per wheel revolution; 0 for none (no quantisation).
    slip_noise : float
        ``sigma`` [1/sqrt(s)], see the module docstring.
    seed : int
        Seed of the slip noise.
    """

    def __init__(self, radius_error: np.ndarray, counts_per_rev: int = 0, slip_noise: float = 0.0,
                 seed: int = 0) -> None:
        self.scale = 1.0 + np.asarray(radius_error, dtype=float)  # (m,)
        m = self.scale.shape[0]
        self.count = 2.0 * math.pi / counts_per_rev if counts_per_rev else 0.0  # [rad] one count
        self.slip_noise = float(slip_noise)  # [1/sqrt(s)]
        self._rng = np.random.default_rng(_streams(seed)[1])
        self.angle = np.zeros(m)  # [rad] accumulated wheel angle as the odometry would count it, unquantised
        self.counts = np.zeros(m)  # whole counts read so far (float, exact up to 2^53)
        self._out = np.empty(m)

    def reset(self) -> None:
        """Zero the accumulated angles and counts (the noise stream goes on)."""
        self.angle[:] = 0.0
        self.counts[:] = 0.0

    def read(self) -> np.ndarray:
        """Accumulated angle as read (m,) [rad]: whole counts if quantised (a new array)."""
        return self.counts * self.count if self.count else self.angle.copy()

    def measure(self, dtheta: np.ndarray, dt: float) -> np.ndarray:
        """Measured increments (m,) [rad] for true increments ``dtheta`` (m,) [rad] over ``dt`` [s].

        Returns a buffer of this object, overwritten by the next call.
        """
        d = np.multiply(self.scale, dtheta, out=self._out)
        if self.slip_noise:
            d += (self.slip_noise / math.sqrt(dt)) * np.abs(dtheta) * self._rng.standard_normal(d.shape[0])
        if not self.count:
            self.angle += d
            return d
        self.angle += d
        counts = np.rint(self.angle / self.count)
        np.subtract(counts, self.counts, out=d)
        d *= self.count
        self.counts = counts
        return d


@dataclass(frozen=True)
class OdometrySample:
    """One wheel odometry estimate: measured at ``stamp_ns``, deliverable at ``due_ns``."""

    stamp_ns: int  # measurement time [ns]
    due_ns: int  # delivery time [ns], stamp + latency
    pose: np.ndarray  # (3,) X [m], Y [m], phi [rad] in odom
    velocity: np.ndarray  # (3,) body v_x [m/s], v_y [m/s], w [rad/s]


class OdometryOutput:
    """Samples of the estimate at ``rate`` [Hz] (0: at each publication), delivered ``latency`` [s] late.

    The simulator calls :meth:`after_step` after every physics step and :meth:`deliver`
    when it publishes a state; samples come out oldest first, each once.
    """

    def __init__(self, rate: float = 0.0, latency: float = 0.0) -> None:
        self.period_ns = round(1e9 / rate) if rate > 0.0 else 0  # [ns], 0: sample at each publication
        self.latency_ns = round(latency * 1e9)  # [ns]
        self._queue: deque[OdometrySample] = deque(maxlen=_MAX_PENDING)
        self._next_ns = 0
        self._vsum = np.zeros(3)
        self._steps = 0

    def reset(self, now_ns: int) -> None:
        """Drop the pending samples; the next sample is due one period after ``now_ns``."""
        self._queue.clear()
        self._next_ns = now_ns + self.period_ns
        self._vsum[:] = 0.0
        self._steps = 0

    def after_step(self, now_ns: int, odometry: WheelOdometry) -> None:
        """Take a sample if one is due at ``now_ns`` [ns] (rate > 0), velocity averaged since the last sample."""
        if not self.period_ns:
            return
        self._vsum += odometry.velocity
        self._steps += 1
        if now_ns >= self._next_ns:
            self._queue.append(OdometrySample(now_ns, now_ns + self.latency_ns, odometry.pose.copy(),
                                              self._vsum / self._steps))
            self._next_ns += self.period_ns * max(1, (now_ns - self._next_ns) // self.period_ns + 1)
            self._vsum[:] = 0.0
            self._steps = 0

    def deliver(self, now_ns: int, odometry: WheelOdometry) -> Iterator[OdometrySample]:
        """Yield the samples due by ``now_ns`` [ns] (at rate 0 the estimate now is sampled first)."""
        if not self.period_ns:
            if not self.latency_ns:  # the ideal, default path: the estimate now, no copies
                yield OdometrySample(now_ns, now_ns, odometry.pose, odometry.velocity)
                return
            self._queue.append(OdometrySample(now_ns, now_ns + self.latency_ns, odometry.pose.copy(),
                                              odometry.velocity.copy()))
        queue = self._queue
        while queue and queue[0].due_ns <= now_ns:
            yield queue.popleft()


class OdometrySensor:
    """Wheel odometry fed through :class:`WheelEncoders`, with its output stream (:class:`OdometryOutput`).

    Parameters
    ----------
    params : VehicleParams
        The vehicle as the odometry knows it (nominal).
    config : SensorConfig
        The sensor settings; all zero: the ideal odometry, increments passed on unchanged.
    """

    def __init__(self, params: VehicleParams, config: SensorConfig | None = None) -> None:
        self.config = cfg = config or SensorConfig()
        self.odometry = WheelOdometry(params)
        n_wheels = 2 * params.n_casters
        self.radius_error = cfg.radius_errors(n_wheels)  # (2n,) relative
        self.encoders = None if cfg.ideal_encoders else WheelEncoders(
            self.radius_error, cfg.encoder_counts_per_rev, cfg.wheel_slip_noise, cfg.sensor_seed)
        self.output = OdometryOutput(cfg.wheel_odom_rate, cfg.wheel_odom_latency)

    @property
    def pose(self) -> np.ndarray:
        """(3,) the estimate now: X [m], Y [m], phi [rad]."""
        return self.odometry.pose

    @property
    def velocity(self) -> np.ndarray:
        """(3,) the estimate now: body v_x [m/s], v_y [m/s], w [rad/s] over the last step."""
        return self.odometry.velocity

    def reset(self, pose: np.ndarray | Sequence[float], now_ns: int = 0) -> None:
        """Restart at ``pose`` at rest at time ``now_ns`` [ns]: estimate, encoders and pending samples."""
        self.odometry.reset(pose)
        if self.encoders is not None:
            self.encoders.reset()
        self.output.reset(now_ns)

    def update(self, dtheta: np.ndarray, swivel0: np.ndarray, swivel1: np.ndarray, dt: float,
               now_ns: int = 0) -> None:
        """One physics step: true increments ``dtheta`` (2n,) [rad], swivel angles (n,) [rad] at both ends.

        ``now_ns`` [ns] is the time at the end of the step (for the output rate).
        """
        if self.encoders is not None:
            dtheta = self.encoders.measure(dtheta, dt)
        self.odometry.update(dtheta, swivel0, swivel1, dt)
        self.output.after_step(now_ns, self.odometry)

    def update_steps(self, dtheta: np.ndarray, swivel0: np.ndarray, swivel1: np.ndarray, dt: float,
                     now_ns: Callable[[int], int]) -> None:
        """:meth:`update` for each row of ``dtheta`` (S, 2n), ``swivel0``, ``swivel1`` (S, n), row k at ``now_ns(k)``.

        The ideal sensors sampled at each publication (the defaults) in one compiled call, where
        the times are not needed; any other setting step by step. The same estimate either way.
        """
        if self.encoders is None and not self.output.period_ns:  # (after_step has nothing to do)
            self.odometry.update_steps(dtheta, swivel0, swivel1, dt)
            return
        for k in range(dtheta.shape[0]):
            self.update(dtheta[k], swivel0[k], swivel1[k], dt, now_ns(k))

    def deliver(self, now_ns: int) -> Iterator[OdometrySample]:
        """The samples to publish at ``now_ns`` [ns], oldest first (see :class:`OdometryOutput`)."""
        return self.output.deliver(now_ns, self.odometry)


def dead_reckoning(params: VehicleParams, config: SensorConfig | None, pose0: np.ndarray, swivel: np.ndarray,
                   wheel_angles: np.ndarray, *, dt: float) -> np.ndarray:
    """Replay a logged run through the sensors and the odometry: poses (T, 3) estimated at each sample.

    Parameters
    ----------
    params : VehicleParams
        The vehicle as the odometry knows it.
    config : SensorConfig or None
        The sensors (None: ideal).
    pose0 : numpy.ndarray
        (3,) starting pose X [m], Y [m], phi [rad] (the true one at the first sample).
    swivel : numpy.ndarray
        (T, n) swivel angles ``alpha_i - phi`` [rad] at the samples.
    wheel_angles : numpy.ndarray
        (T, 2n) true wheel angles [rad] at the samples.
    dt : float
        Sample period [s].
    """
    sensor = OdometrySensor(params, config)
    sensor.reset(pose0)
    out = np.empty((wheel_angles.shape[0], 3))
    out[0] = sensor.pose
    dtheta = np.diff(wheel_angles, axis=0)
    for k in range(dtheta.shape[0]):
        sensor.update(dtheta[k], swivel[k], swivel[k + 1], dt)
        out[k + 1] = sensor.pose
    return out
