"""The vehicle as a MuJoCo model (MJCF text), generated from ``VehicleParams``.

MuJoCo is an independent physics engine to compare our model against (speed and
accuracy, ``bench/bench_mujoco.py``); it is not part of the simulator. This module
only writes XML text (``xml.etree``) and does not import ``mujoco``, which is a
benchmark and test dependency only::

    import mujoco
    from asoc_ugv_sim import VehicleParams
    from asoc_ugv_sim.mjcf import vehicle_mjcf

    model = mujoco.MjModel.from_xml_string(vehicle_mjcf(VehicleParams.table2()))

Modelling choices (docs/model.md, "The MuJoCo vehicle"):

* The body (``base_link``) moves on three slide joints x, y, z along the world axes
  and one hinge ``phi`` about the vertical, in that order, so that ``qpos`` and
  ``qvel`` of these joints are our ``X, Y, phi`` and their inertial-frame rates. It
  cannot roll or pitch: our model is planar. The z slide is there so that the
  weight loads the wheels through the contacts (``(m_u + n m) g / 2n`` on each
  wheel, 39.5 N on Table II): friction needs a normal force, and a fixed height
  would set the normal force by the penetration instead of by the load.
* Caster i is a body at ``p_i`` on a free vertical hinge ``caster{i}_swivel_joint``;
  at zero swivel its x axis is the body's, so the joint angle is ``alpha_i - phi``
  (as in JointState) and ``c1`` is the caster's x axis. Its two wheels hang at
  ``-L_O c1 -+ (L_S / 2) c2`` (right, left) on hinges about ``c2`` (+y of the caster),
  so a positive wheel angle rolls the caster forward along ``c1``, as in our model.
* Masses: the caster link gets ``m - 2 m_w`` and the c.o.m. and yaw inertia that
  make the assembly (link and two wheels) have the mass ``m``, the c.o.m. ``b``
  ahead of the axle and the yaw inertia ``J_C`` of the parameters; any wheel mass
  ``m_w`` gives the same dynamics. Each wheel spins with ``j_W``. Inertias about
  axes that cannot turn (roll and pitch) do not matter and are set to keep
  MuJoCo's triangle inequality.
* Actuators: one motor per wheel hinge with gear ``k``, in the torque order (right,
  then left wheel of caster 0, then caster 1, ...), so ``ctrl`` is our ``tau``.

Contacts: each wheel is a sphere of radius r touching a plane at one point, with
sliding friction only (``condim`` 3: the sphere pivots freely about the vertical,
like the model's point contact); friction 5, so that traction stays far from the
friction limit (with friction 1 the wheels slide at up to 0.8 m/s under the
benchmark's torques); solref (0.002, 1) (time constant [s], damping ratio;
``timeconst=None`` gives 2 dt, the smallest MuJoCo accepts, which keeps the creep
proportional to dt; 0.02 s, MuJoCo's default, makes the error 4 to 20 times larger);
solimp (0.95, 0.99, 0.001); elliptic friction cones, ``impratio`` 10 and 10
``noslip`` iterations (on the benchmark's profiles these change the error by less
than 30 %); the ``implicitfast`` integrator. What remains is a creep of the wheels
(sideways and along their rolling direction) that the rolling constraints of our
model do not have: 1.4 mm/s to 11 mm/s at dt = 1 ms, 0.8 mm to 15 mm of position
after 2 s (docs/benchmarks.md, section 2).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from . import interface
from .params import VehicleParams

__all__ = ["BODY_JOINTS", "MjcfError", "actuator_names", "vehicle_mjcf"]

#: The body's joints, in their order in ``qpos``: slides along world x, y, z, then the yaw hinge.
BODY_JOINTS = ("x", "y", "z", "phi")

GRAVITY = 9.81  # [m/s^2]
#: Inertia of a wheel about its two non-spin axes, as a fraction of j_W: a thin disc has 1/2;
#: slightly more keeps MuJoCo's triangle inequality strict (only the yaw one matters, through J_C).
_WHEEL_TRANSVERSE = 0.5005


class MjcfError(ValueError):
    """The parameters cannot be written as a MuJoCo model (e.g. the wheels alone exceed J_C)."""


def actuator_names(n: int) -> list[str]:
    """Name the 2n wheel motors, in the torque order (right, then left wheel of caster 0, then 1, ...)."""
    return [name.removesuffix("_joint") + "_motor" for name in interface.wheel_joint_names(n)]


def _fmt(value: float) -> str:
    return f"{value:.10g}"


def _vec(*values: float) -> str:
    return " ".join(_fmt(v) for v in values)


def _caster_link(params: VehicleParams, wheel_mass: float) -> tuple[float, float, float]:
    """Mass [kg], c.o.m. along c1 from the swivel axis [m] and yaw inertia [kg m^2] of a caster without wheels.

    Chosen so that link and wheels together have m, the c.o.m. b ahead of the axle and J_C.
    """
    m, b, l_o = params.caster_mass, params.caster_com_offset, params.caster_offset
    half_split = 0.5 * params.wheel_split
    link_mass = m - 2.0 * wheel_mass
    if not link_mass > 0.0:
        msg = f"wheel_mass {wheel_mass!r} kg: two wheels must weigh less than caster_mass {m!r} kg"
        raise MjcfError(msg)
    com = -(l_o - b)  # assembly c.o.m. on the caster's x axis [m]
    link_com = (m * com + 2.0 * wheel_mass * l_o) / link_mass
    wheel_yaw = _WHEEL_TRANSVERSE * params.wheel_inertia
    wheels = 2.0 * (wheel_yaw + wheel_mass * ((-l_o - com) ** 2 + half_split**2))
    link_inertia = params.caster_inertia - wheels - link_mass * (link_com - com) ** 2
    if not link_inertia > 0.0:
        msg = (
            f"caster_inertia {params.caster_inertia!r} kg m^2 is not more than the wheels' own share "
            f"{params.caster_inertia - link_inertia:.6g} kg m^2 (lighter wheel_mass helps)"
        )
        raise MjcfError(msg)
    return link_mass, link_com, link_inertia


def _add_caster(
    body: ET.Element,
    params: VehicleParams,
    i: int,
    *,
    link: tuple[float, float, float],
    wheel_mass: float,
    contact: dict[str, str],
) -> None:
    """Add caster ``i`` (at ``p_i``) to ``body``: its swivel, its link (``link``: mass, c.o.m., inertia), two wheels."""
    n = params.n_casters
    r, l_o, half_split = params.wheel_radius, params.caster_offset, 0.5 * params.wheel_split
    link_mass, link_com, link_inertia = link
    px, py = params.mount_points[i]
    caster = ET.SubElement(body, "body", name=f"caster{i}", pos=_vec(px, py, 0.0))
    ET.SubElement(caster, "joint", name=interface.swivel_joint_names(n)[i], type="hinge", axis="0 0 1")
    ET.SubElement(
        caster, "inertial", pos=_vec(link_com, 0.0, 0.0), mass=_fmt(link_mass),
        diaginertia=_vec(link_inertia, link_inertia, link_inertia),
    )  # fmt: skip
    ET.SubElement(
        caster, "geom", type="capsule", fromto=_vec(0.0, 0.0, 0.4 * r, -l_o, 0.0, 0.4 * r), size=_fmt(0.12 * r),
        contype="0", conaffinity="0",
    )  # fmt: skip
    transverse = _WHEEL_TRANSVERSE * params.wheel_inertia
    wheel_joints = interface.wheel_joint_names(n)[2 * i : 2 * i + 2]
    for side, lateral, joint in zip(interface.WHEEL_SIDES, (-half_split, half_split), wheel_joints, strict=True):
        wheel = ET.SubElement(caster, "body", name=f"caster{i}_{side}_wheel", pos=_vec(-l_o, lateral, 0.0))
        ET.SubElement(wheel, "joint", name=joint, type="hinge", axis="0 1 0")
        ET.SubElement(
            wheel, "inertial", pos="0 0 0", mass=_fmt(wheel_mass),
            diaginertia=_vec(transverse, params.wheel_inertia, transverse),
        )  # fmt: skip
        # contype 0, conaffinity 1: a wheel touches the floor (contype 1) but no other wheel.
        ET.SubElement(
            wheel, "geom", name=f"caster{i}_{side}_wheel", type="sphere", size=_fmt(r),
            contype="0", conaffinity="1", rgba=".2 .2 .2 1", **contact,
        )  # fmt: skip


def vehicle_mjcf(
    params: VehicleParams,
    *,
    dt: float = 1e-3,
    timeconst: float | None = 0.002,
    friction: float = 5.0,
    wheel_mass: float = 0.01,
    name: str | None = None,
) -> str:
    """MJCF text of the vehicle on a floor (see the module docstring for the modelling choices).

    Parameters
    ----------
    params : VehicleParams
        The vehicle: any n >= 2 and mounting; masses, inertias and geometry from here.
    dt : float
        MuJoCo's time step [s].
    timeconst : float or None
        Contact solref time constant [s]; None gives 2 dt (MuJoCo's smallest).
    friction : float
        Sliding friction coefficient of the wheel-floor contacts [-].
    wheel_mass : float
        Mass of one wheel [kg], part of ``caster_mass``; any value gives the same dynamics.
    name : str or None
        Model name; default ``asoc{n}``.

    Returns
    -------
    str
        The MJCF document (joints ``interface.joint_names(n)`` plus ``BODY_JOINTS``,
        actuators ``actuator_names(n)`` in the torque order).

    Raises
    ------
    MjcfError
        ``dt``, ``timeconst``, ``friction`` or ``wheel_mass`` out of range, ``wheel_inertia`` zero
        (a wheel hinge needs inertia), or ``caster_inertia`` too small for the wheels.
    """
    if not dt > 0.0:
        raise MjcfError(f"dt must be > 0 [s], got {dt!r}")
    timeconst = 2.0 * dt if timeconst is None else timeconst
    if not timeconst > 0.0:
        raise MjcfError(f"timeconst must be > 0 [s], got {timeconst!r}")
    if not friction > 0.0:
        raise MjcfError(f"friction must be > 0, got {friction!r}")
    if not wheel_mass > 0.0:
        raise MjcfError(f"wheel_mass must be > 0 [kg], got {wheel_mass!r}")
    if not params.wheel_inertia > 0.0:
        raise MjcfError("vehicle.wheel_inertia (j_W): MuJoCo needs > 0 (a wheel hinge without inertia is singular)")
    n = params.n_casters
    r = params.wheel_radius
    link = _caster_link(params, wheel_mass)
    contact = {
        "condim": "3",
        "friction": f"{_fmt(friction)} 0 0",
        "solref": f"{_fmt(timeconst)} 1",
        "solimp": "0.95 0.99 0.001",
    }

    root = ET.Element("mujoco", model=name or f"asoc{n}")
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false")
    option = ET.SubElement(
        root,
        "option",
        timestep=_fmt(dt),
        integrator="implicitfast",
        cone="elliptic",
        impratio="10",
        noslip_iterations="10",
        iterations="100",
        tolerance="1e-10",
        gravity=_vec(0.0, 0.0, -GRAVITY),
    )
    ET.SubElement(option, "flag", energy="disable", contact="enable")
    world = ET.SubElement(root, "worldbody")
    # Planes collide as infinite planes; size 0 also draws them infinite.
    ET.SubElement(world, "geom", name="floor", type="plane", size="0 0 0.05", rgba=".8 .8 .8 1", **contact)

    # The sphere centres sit at height r: the wheels touch the floor at the start.
    body = ET.SubElement(world, "body", name=interface.BASE_FRAME, pos=_vec(0.0, 0.0, r))
    kinds = ("slide", "slide", "slide", "hinge")
    axes = ("1 0 0", "0 1 0", "0 0 1", "0 0 1")
    for joint, kind, axis in zip(BODY_JOINTS, kinds, axes, strict=True):
        ET.SubElement(body, "joint", name=joint, type=kind, axis=axis)
    j_body = params.chassis_inertia  # isotropic: roll and pitch are locked, only the yaw entry acts
    ET.SubElement(
        body, "inertial", pos="0 0 0", mass=_fmt(params.chassis_mass), diaginertia=_vec(j_body, j_body, j_body)
    )
    extent = max(*params.caster_mount_radius, r)
    ET.SubElement(
        body, "geom", type="box", size=_vec(0.7 * extent, 0.7 * extent, 0.02), pos=_vec(0.0, 0.0, 0.75 * r),
        contype="0", conaffinity="0", rgba=".3 .5 .8 .6",
    )  # fmt: skip

    for i in range(n):
        _add_caster(body, params, i, link=link, wheel_mass=wheel_mass, contact=contact)

    actuators = ET.SubElement(root, "actuator")
    for joint, motor in zip(interface.wheel_joint_names(n), actuator_names(n), strict=True):
        ET.SubElement(actuators, "motor", name=motor, joint=joint, gear=_fmt(params.gear_ratio))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"
