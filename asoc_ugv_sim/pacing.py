"""Real-time pacing of the simulator's physics steps (wall and sim time modes), without ROS.

:class:`Pacer` says how many physics steps are due at a wall-clock reading, gives up
simulated time when the simulation falls too far behind (a slip) and counts late steps;
the simulator node (:mod:`asoc_ugv_sim.simulator_node`) feeds it ``time.monotonic()``.
"""

from __future__ import annotations

__all__ = ["Pacer"]


class Pacer:
    """Real-time pacing of the physics steps (wall and sim modes): which steps are due, slips, lateness.

    Step k (counted from 0) is due at wall time ``wall0 + (k + 1) dt``. ROS-free: the
    node passes ``time.monotonic()`` readings [s] and its step counter.

    Parameters
    ----------
    physics_rate : float
        [Hz], ``1 / dt``.
    tick_period : float
        Period of the pacing timer [s]: a step computed at a tick may be that much late by design.
    max_catchup : float
        Most simulated time [s] computed in one go; beyond it the simulation slips.
    wall0 : float
        Pacing origin, a ``time.monotonic()`` reading [s].
    """

    def __init__(self, physics_rate: float, tick_period: float, max_catchup: float, wall0: float) -> None:
        self.rate = physics_rate  # [Hz]
        self.dt = 1.0 / physics_rate  # [s]
        self.tick_period = tick_period  # [s]
        self.cap = max(1, int(max_catchup * physics_rate))  # [steps]
        # A step computed at a tick may be up to one tick period after its due time by design;
        # it is late if it comes more than one physics period after that.
        self.allowed = tick_period + self.dt  # [s]
        self.wall0 = wall0  # [s], moves on at each slip
        self.slip_ns = 0  # simulated time given up to slips [ns]
        self.slips = 0
        self.late = 0  # late steps since the start
        self.late_window = 0  # late steps in the current diagnostics window
        self.max_lateness = 0.0  # [s] in the current window

    def due(self, now: float, k: int) -> tuple[int, int]:
        """Return (steps to compute now, steps skipped by a slip) at wall time ``now`` [s] after step ``k``.

        Too far behind real time (an overloaded machine, a suspended process), the steps
        beyond ``max_catchup`` are given up: the pacing origin moves on by that much,
        counted as late steps and one slip.
        """
        due = int((now - self.wall0) * self.rate) - k
        if due <= self.cap:
            return max(due, 0), 0
        skipped = due - self.cap
        self.wall0 += skipped * self.dt
        self.slip_ns += round(skipped * self.dt * 1e9)
        self.slips += 1
        self.late += skipped
        self.late_window += skipped
        return self.cap, skipped

    def record(self, now: float, k: int) -> None:
        """Step ``k`` was computed at wall time ``now`` [s]: count it late if it is."""
        lateness = now - (self.wall0 + k * self.dt)
        if lateness > self.allowed:
            self.late += 1
            self.late_window += 1
        self.max_lateness = max(self.max_lateness, lateness)

    def new_window(self) -> None:
        """Start a diagnostics window (late steps and maximum lateness from zero)."""
        self.late_window = 0
        self.max_lateness = 0.0
