"""``simulate``: offline open-loop simulation of a vehicle, no ROS.

Drives every wheel with the same torque for a while, then coasts, and prints
the final state, the kinetic energy and the work done by the motors (their
difference is the integrator's energy error).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .model import AsocModel
from .params import add_vehicle_argument, vehicle_or_report

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="simulate", description=__doc__.split("\n\n")[0])
    add_vehicle_argument(p)
    p.add_argument("--model", choices=("exact", "paper"), default="exact", help="dynamics variant")
    p.add_argument("--dt", type=float, default=1e-3, help="integration step [s]")
    p.add_argument("--drive-time", type=float, default=1.0, help="time with torque applied [s]")
    p.add_argument("--coast-time", type=float, default=1.0, help="time coasting with zero torque [s]")
    p.add_argument("--torque", type=float, default=1.0, help="torque on every wheel while driving [N m]")
    p.add_argument("--heading", type=float, default=0.3, help="initial absolute caster heading [rad]")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    args = _parser().parse_args(argv)
    params = vehicle_or_report(args.params, "simulate")
    if params is None:
        return 2
    if not args.dt > 0:
        print("simulate: --dt must be > 0", file=sys.stderr)
        return 2
    model = AsocModel(params, args.model)
    x = model.initial_state(caster_headings=args.heading)
    tau = np.full(2 * model.n, args.torque)
    drive_steps = round(args.drive_time / args.dt)
    work = 0.0
    for _ in range(drive_steps):
        _, omega0 = model.caster_rates(x)
        model.step(x, tau, args.dt)
        _, omega1 = model.caster_rates(x)
        work += float(tau @ (0.5 * (omega0 + omega1))) * params.gear_ratio * args.dt
    model.step(x, np.zeros(2 * model.n), args.dt, round(args.coast_time / args.dt))
    pose, vel, alpha, _ = model.split(x)
    energy = model.kinetic_energy(x)
    print(f"vehicle: {model.n} casters, model {args.model}, dt {args.dt:g} s")
    print(f"pose      X {pose[0]:+.4f} m  Y {pose[1]:+.4f} m  phi {pose[2]:+.4f} rad")
    print(f"velocity  Xdot {vel[0]:+.4f} m/s  Ydot {vel[1]:+.4f} m/s  phidot {vel[2]:+.4f} rad/s")
    print("casters   alpha " + " ".join(f"{a:+.4f}" for a in alpha) + " rad")
    print(f"energy    kinetic {energy:.6f} J, motor work {work:.6f} J (trapezoid), difference {energy - work:+.2e} J")
    return 0


if __name__ == "__main__":
    sys.exit(main())
