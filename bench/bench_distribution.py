"""Controller tick per torque distribution, and the bounded QP against scipy's solvers.

Run: ``.venv/bin/python bench/bench_distribution.py`` (about 20 s).

* ``InverseDynamicsController.compute`` on the Table II vehicle at random states
  (up to 1.5 m/s, random caster headings) with each distribution; ``bounded``
  under a 1 N m limit that binds on most of these states (target: < 0.2 ms a tick);
* the bounded problem alone: our compiled active-set solver against scipy's
  ``lsq_linear`` (BVLS, the same penalised problem) and ``minimize`` (SLSQP, the
  equality-constrained QP), the libraries that could have been used instead.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from _common import print_header, time_call
from scipy.optimize import lsq_linear, minimize

from asoc_ugv_control import _alloc_kernels
from asoc_ugv_control.controllers import InverseDynamicsController
from asoc_ugv_control.distribution import DISTRIBUTIONS, bounded_torques
from asoc_ugv_control.trajectory import Reference
from asoc_ugv_sim import AsocModel, VehicleParams

LIMIT = 1.0  # [N m]
N_STATES = 200


def main() -> int:
    """Print the figures."""
    print_header("bench_distribution: controller tick per torque distribution", modules=("numpy", "numba", "scipy"))
    model = AsocModel(VehicleParams.table2(), "exact")
    rng = np.random.default_rng(0)
    states = [model.initial_state(pose=(0.0, 0.0, rng.uniform(-math.pi, math.pi)), velocity=rng.uniform(-1, 1, 3),
                                  caster_headings=rng.uniform(-math.pi, math.pi, 4)) for _ in range(N_STATES)]
    refs = [Reference(x[0:3] + rng.normal(0, 0.05, 3), x[3:6] + rng.normal(0, 0.1, 3), rng.normal(0, 1.5, 3))
            for x in states]
    omegas = [model.caster_rates(x)[1] for x in states]
    print(f"## InverseDynamicsController.compute, {N_STATES} random states [us per tick: best / median of 7]")
    for dist in DISTRIBUTIONS:
        for limit in (math.inf, LIMIT):
            ctrl = InverseDynamicsController(model, torque_distribution=dist, torque_limit=limit)

            def ticks(ctrl: InverseDynamicsController = ctrl) -> None:
                for x, om, ref in zip(states, omegas, refs, strict=True):
                    ctrl.compute(x[0:3], x[3:6], x[6:10], om, ref)

            t = time_call(ticks, number=5)
            ctrl.reset()
            ticks()
            held = ctrl.saturation_count / (len(states) * 8)  # of the 8 torques of one pass
            label = f"{dist}, limit {'none' if math.isinf(limit) else f'{limit:g} N m'}"
            print(f"{label:28s} {t.us(N_STATES)}   (torques limited: {100 * held:.0f} %)")
    print()
    problems = []
    for x, ref in zip(states, refs, strict=True):
        amat, c = model.torque_map(x)
        problems.append((amat, ref.acceleration - c))
    print(f"## the bounded problem alone, limit {LIMIT:g} N m [us per solve: best / median of 7]")

    def ours() -> None:
        for amat, rhs in problems:
            bounded_torques(amat, rhs, LIMIT)

    def bvls() -> None:
        for amat, rhs in problems:
            eps = _alloc_kernels.PENALTY * np.trace(amat @ amat.T) / 3.0
            stacked = np.vstack([amat / math.sqrt(eps), np.eye(8)])
            lsq_linear(stacked, np.concatenate([rhs / math.sqrt(eps), np.zeros(8)]), bounds=(-LIMIT, LIMIT),
                       method="bvls")

    def slsqp() -> None:
        for amat, rhs in problems[:20]:
            minimize(lambda t: 0.5 * t @ t, np.zeros(8), jac=lambda t: t, bounds=[(-LIMIT, LIMIT)] * 8,
                     constraints=[{"type": "eq", "fun": lambda t, a=amat, r=rhs: a @ t - r,
                                   "jac": lambda _t, a=amat: a}], method="SLSQP")

    print(f"{'ours (compiled active set)':28s} {time_call(ours, number=3).us(N_STATES)}")
    print(f"{'scipy lsq_linear (BVLS)':28s} {time_call(bvls, number=1, repeat=3).us(N_STATES)}")
    print(f"{'scipy minimize (SLSQP)':28s} {time_call(slsqp, number=1, repeat=3).us(20)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
