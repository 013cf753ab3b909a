"""Vehicles for the tests: random but physical parameter sets (shared by the model tests)."""

from __future__ import annotations

import numpy as np

from asoc_ugv_sim.params import VehicleParams


def random_params(rng: np.random.Generator, n: int) -> VehicleParams:
    """A random physical vehicle: unequal mount radii, L_S / (2 L_O) != 1, k != 1."""
    while True:
        angle = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
        gaps = np.diff(np.concatenate((angle, angle[:1] + 2.0 * np.pi)))
        if gaps.min() > 0.3:
            break
    wheel_split = float(rng.uniform(0.15, 0.4))
    caster_offset = float(rng.uniform(0.05, 0.2))
    while abs(wheel_split / (2.0 * caster_offset) - 1.0) < 0.05:  # keep away from Table II's ratio 1
        caster_offset = float(rng.uniform(0.05, 0.2))
    return VehicleParams(
        chassis_mass=float(rng.uniform(1.0, 20.0)),
        chassis_inertia=float(rng.uniform(0.05, 2.0)),
        caster_mass=float(rng.uniform(1.0, 10.0)),
        caster_inertia=float(rng.uniform(0.01, 0.3)),
        caster_com_offset=float(rng.uniform(0.0, 0.1)),
        wheel_split=wheel_split,
        caster_offset=caster_offset,
        wheel_radius=float(rng.uniform(0.04, 0.15)),
        wheel_inertia=float(rng.uniform(0.0, 0.01)),
        gear_ratio=float(rng.uniform(0.5, 20.0)),
        caster_mount_radius=tuple(float(x) for x in rng.uniform(0.2, 0.6, n)),
        caster_mount_angle=tuple(float(x) for x in angle),
    )
