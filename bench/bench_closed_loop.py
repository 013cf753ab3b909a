"""Closed-loop vehicles per second: our compiled closed loop against MuJoCo's open-loop rollout, same run.

Run: ``.venv/bin/python bench/bench_closed_loop.py [--quick]`` (about a minute).

* ours: ``asoc_ugv_control.closed_loop.simulate_batch`` over N = 1000 vehicles on
  the step trajectory (3 m/s): inverse-dynamics control at 200 Hz (zero-order
  hold, each distribution), the exact-model plant by RK4 at 1 kHz, every vehicle
  with its own gains (a spread of K_P), ``log=False``;
* MuJoCo: ``mujoco.rollout`` of the same vehicle (``asoc_ugv_sim.mjcf.vehicle_mjcf``),
  1000 copies in motion, open loop (its controls given beforehand: no controller
  at all), dt = 1 ms, the best of the calling thread and pools of 1 and 2 threads,
  as ``bench/bench_mujoco.py`` measures it.

Figures are vehicle-steps/s, a step being 1 ms of simulated time (one RK4 step
for us, one ``mj_step`` for MuJoCo); ours includes the controller's 200 Hz ticks.
"""

from __future__ import annotations

import argparse
import sys
import time

import numba
import numpy as np
from _common import print_header, time_call
from bench_mujoco import PROFILES, Source, _rate, in_motion, map_vehicle, mujoco, rollout

from asoc_ugv_control.closed_loop import simulate_batch
from asoc_ugv_control.reproduce import scenarios
from asoc_ugv_control.trajectory import Trajectory
from asoc_ugv_sim import VehicleParams

N_VEHICLES = 1000


def best_rollout(params: VehicleParams, steps: int, repeat: int) -> float:
    """MuJoCo's best open-loop rollout rate over 1000 copies [vehicle-steps/s] (printing each figure)."""
    vehicle = map_vehicle(Source(params).model(), params, "generated model")
    start = in_motion(vehicle, PROFILES[0].torques(params))
    steps = min(steps, start.ctrl.shape[0])
    init = np.tile(start.state, (N_VEHICLES, 1))
    ctrl = np.ascontiguousarray(np.tile(start.ctrl[None, :steps], (N_VEHICLES, 1, 1)))
    state_out = np.empty((N_VEHICLES, steps, start.state.size))
    best = 0.0
    for nthread, label in ((0, "calling thread"), (1, "pool of 1 thread"), (2, "pool of 2 threads")):
        with rollout.Rollout(nthread=nthread) as pool:
            datas = [mujoco.MjData(vehicle.model) for _ in range(max(1, nthread))]
            t = time_call(lambda: pool.rollout(vehicle.model, datas, init, ctrl, state=state_out),  # noqa: B023 (timed at once, inside the iteration)
                          repeat=repeat, number=1)
        best = max(best, N_VEHICLES * steps / t.best)
        print(_rate(f"MuJoCo rollout, open loop, {N_VEHICLES} copies, {label}", N_VEHICLES * steps, t))
    return best


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the figures."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    args = p.parse_args(argv)
    repeat = 2 if args.quick else 5
    t_end = 0.5 if args.quick else 2.0  # [s] simulated per vehicle
    params = VehicleParams.table2()
    print_header("bench_closed_loop: compiled closed loop (N vehicles) against MuJoCo's open-loop rollout",
                 extra=[f"vehicles: {N_VEHICLES} Table II vehicles, step trajectory, {t_end:g} s each, "
                        f"numba {numba.get_num_threads()} threads"])
    t0 = time.perf_counter()
    sc = next(s for s in scenarios() if s.name == "step")
    traj = Trajectory.from_poses(sc.poses, nominal_speed=sc.speed, corner="blend", max_accel=sc.max_accel)
    kp = np.linspace(2.0, 4.0, N_VEHICLES)[:, None] * np.ones(3)
    steps = round(t_end * 1000.0)  # 1 kHz plant steps per vehicle
    print(f"## closed loop, ours [vehicle-steps/s: best (median of {repeat})], {steps} steps per vehicle")
    ours = {}
    for dist, limit in (("paper", np.inf), ("min_norm", np.inf), ("bounded", 1.0)):
        def run(dist: str = dist, limit: float = limit) -> None:
            simulate_batch([traj] * N_VEHICLES, params, t_end=t_end - 0.005, kp=kp, torque_limit=limit,
                           torque_distribution=dist, log=False)  # type: ignore[arg-type]
        t = time_call(run, repeat=repeat, number=1)
        ours[dist] = N_VEHICLES * steps / t.best
        print(_rate(f"ours simulate_batch, closed loop, {dist}" + (f" (limit {limit:g} N m)" if limit < np.inf else ""),
                    N_VEHICLES * steps, t))
    mj = best_rollout(params, steps=50 if args.quick else 200, repeat=repeat)
    for dist, rate in ours.items():
        print(f"ratio ours closed loop ({dist}) / best MuJoCo open-loop rollout: {rate / mj:6.1f} x   (aim >= 20)")
    print(f"(wall time of this run: {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
