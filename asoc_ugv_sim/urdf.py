"""The vehicle as a URDF document, generated from ``VehicleParams``: what ``/robot_description`` carries.

ROS-free: it writes XML text (``xml.etree``). The tree and the joint origins are those of
:mod:`asoc_ugv_sim.transforms` (the /tf the simulator publishes)::

    from asoc_ugv_sim import VehicleParams
    from asoc_ugv_sim.urdf import vehicle_urdf

    text = vehicle_urdf(VehicleParams.table2())

From a shell (the committed ``urdf/asoc_ugv.urdf`` is made this way, and a test checks it)::

    python -m asoc_ugv_sim.urdf config/asoc_ugv.yaml [--prefix robot1/] > urdf/asoc_ugv.urdf

Links and joints, for any n and mounting:

* ``base_link``: the body frame on the floor, without inertia (KDL, and so
  robot_state_publisher, refuses an inertia on the root link); ``chassis`` on the fixed
  joint ``chassis_joint`` at the wheel axle height r carries ``chassis_mass`` (m_u) and
  ``chassis_inertia`` (J) and draws a box.
* Caster i: ``caster{i}_link`` on the continuous joint ``caster{i}_swivel_joint`` about z
  at ``p_i`` (the swivel turns without limit); two wheels ``caster{i}_{right,left}_wheel_link``
  on continuous joints about the caster's y axis (their axles) at ``-L_O c1 -+ (L_S / 2) c2``.
  Joint names are ``interface.joint_names(n)``, in that order.
* Masses and inertias as in the MuJoCo model (:mod:`asoc_ugv_sim.mjcf`, whose derivation is
  reused): the caster link gets ``m - 2 m_w`` and the c.o.m. and yaw inertia that make the
  assembly (link and two wheels) have the mass m, the c.o.m. b ahead of the axle and the yaw
  inertia J_C of the parameters; each wheel spins with j_W. Inertias about axes that cannot
  turn in the planar model (roll, pitch) are set isotropic.
* Geometry: a box for the chassis, a box for each caster's fork, cylinders for the wheels
  (also their collision shapes).
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence

from . import interface
from .mjcf import _WHEEL_TRANSVERSE, MjcfError, _caster_link
from .params import ParameterError, VehicleParams, load_vehicle_params
from .transforms import chassis_offset, swivel_mount, wheel_mount

__all__ = ["WHEEL_MASS", "UrdfError", "main", "vehicle_urdf"]

#: Default mass of one wheel [kg], part of caster_mass (as in the MuJoCo model; any value gives the same dynamics).
WHEEL_MASS = 0.01
_ZERO = 1e-12  # [m], [kg], ...: values below this are written as 0 (round-off of the mounting points)
_MATERIALS = {"chassis": ".3 .5 .8 1", "caster": ".6 .6 .6 1", "wheel": ".15 .15 .15 1"}  # RGBA


class UrdfError(ValueError):
    """The parameters cannot be written as a URDF (e.g. the wheels alone exceed J_C)."""


def _fmt(value: float) -> str:
    return f"{value:.10g}" if abs(value) > _ZERO else "0"  # cos(pi / 2) is 6e-17: write 0


def _vec(values: Sequence[float]) -> str:
    return " ".join(_fmt(v) for v in values)


def _inertial(link: ET.Element, mass: float, com: Sequence[float], diagonal: Sequence[float]) -> None:
    """Give ``link`` a mass [kg] at ``com`` [m] with principal inertias ``diagonal`` [kg m^2] along its axes."""
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_vec(com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_fmt(mass))
    ixx, iyy, izz = diagonal
    ET.SubElement(
        inertial, "inertia", ixx=_fmt(ixx), ixy="0", ixz="0", iyy=_fmt(iyy), iyz="0", izz=_fmt(izz)
    )


def _shape(
    link: ET.Element, material: str, geometry: tuple[str, dict[str, str]], xyz: Sequence[float],
    rpy: Sequence[float] = (0.0, 0.0, 0.0), *, collision: bool = False,
) -> None:  # fmt: skip
    """Draw ``link`` with one ``geometry`` (tag, attributes) at ``xyz`` [m], ``rpy`` [rad]; also as collision."""
    for tag in ("visual", "collision") if collision else ("visual",):
        element = ET.SubElement(link, tag)
        ET.SubElement(element, "origin", xyz=_vec(xyz), rpy=_vec(rpy))
        ET.SubElement(ET.SubElement(element, "geometry"), geometry[0], **geometry[1])
        if tag == "visual":
            ET.SubElement(element, "material", name=material)


def _joint(
    robot: ET.Element, name: str, kind: str, parent: str, child: str, *, xyz: Sequence[float],
    axis: str | None = None,
) -> None:  # fmt: skip
    """Add a joint (``kind`` fixed or continuous) from ``parent`` to ``child`` at ``xyz`` [m], about ``axis``."""
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=_vec(xyz), rpy="0 0 0")
    if axis is not None:
        ET.SubElement(joint, "axis", xyz=axis)


def _caster_links(robot: ET.Element, params: VehicleParams, prefix: str, wheel_mass: float) -> None:
    """Add the n caster links and their 2n wheel links (inertia, geometry) to ``robot``."""
    n = params.n_casters
    r, l_o = params.wheel_radius, params.caster_offset
    try:
        link_mass, link_com, link_inertia = _caster_link(params, wheel_mass)
    except MjcfError as exc:
        raise UrdfError(str(exc)) from None
    transverse = _WHEEL_TRANSVERSE * params.wheel_inertia  # wheel about its non-spin axes [kg m^2]
    width = min(0.4 * r, 0.5 * params.wheel_split)  # wheel tread width [m], drawing only
    fork = ("box", {"size": _vec((l_o, 0.24 * r, 0.24 * r))})
    wheel = ("cylinder", {"radius": _fmt(r), "length": _fmt(width)})
    for frame in interface.caster_frame_names(n):
        link = ET.SubElement(robot, "link", name=prefix + frame)
        _inertial(link, link_mass, (link_com, 0.0, 0.0), (link_inertia,) * 3)
        _shape(link, "caster", fork, (-0.5 * l_o, 0.0, 0.4 * r))
    for frame in interface.wheel_frame_names(n):
        link = ET.SubElement(robot, "link", name=prefix + frame)
        _inertial(link, wheel_mass, (0.0, 0.0, 0.0), (transverse, params.wheel_inertia, transverse))
        # A URDF cylinder's axis is z: turned onto the axle (y).
        _shape(link, "wheel", wheel, (0.0, 0.0, 0.0), (0.5 * math.pi, 0.0, 0.0), collision=True)


def vehicle_urdf(
    params: VehicleParams, *, prefix: str = "", wheel_mass: float = WHEEL_MASS, name: str | None = None
) -> str:
    """URDF text of the vehicle (see the module docstring for the links, joints and inertias).

    Parameters
    ----------
    params : VehicleParams
        The vehicle: any n >= 2 and mounting.
    prefix : str
        Put before every link name (the simulator's ``tf_frame_prefix``, so that the links are
        the /tf frames); joint names stay ``interface.joint_names(n)``, as in /joint_states.
    wheel_mass : float
        Mass of one wheel [kg], part of ``caster_mass``.
    name : str or None
        Robot name; default ``asoc{n}``.

    Returns
    -------
    str
        The URDF document.

    Raises
    ------
    UrdfError
        ``wheel_mass`` out of range, or ``caster_inertia`` too small for the wheels.
    """
    if not wheel_mass > 0.0:
        raise UrdfError(f"wheel_mass must be > 0 [kg], got {wheel_mass!r}")
    n = params.n_casters
    r = params.wheel_radius
    robot = ET.Element("robot", name=name or f"asoc{n}")
    robot.append(ET.Comment(" Generated by asoc_ugv_sim.urdf.vehicle_urdf from the vehicle parameters: do not edit. "))
    for material, rgba in _MATERIALS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=material), "color", rgba=rgba)

    base, chassis = prefix + interface.BASE_FRAME, prefix + interface.CHASSIS_FRAME
    ET.SubElement(robot, "link", name=base)
    link = ET.SubElement(robot, "link", name=chassis)
    j_body = params.chassis_inertia  # isotropic: only the yaw entry acts in the planar model
    _inertial(link, params.chassis_mass, (0.0, 0.0, 0.0), (j_body, j_body, j_body))
    extent = max(*params.caster_mount_radius, r)
    _shape(link, "chassis", ("box", {"size": _vec((1.4 * extent, 1.4 * extent, 0.04))}), (0.0, 0.0, 0.75 * r),
           collision=True)
    _caster_links(robot, params, prefix, wheel_mass)

    _joint(robot, interface.CHASSIS_FRAME + "_joint", "fixed", base, chassis, xyz=chassis_offset(params))
    casters = [prefix + frame for frame in interface.caster_frame_names(n)]
    for i, joint in enumerate(interface.swivel_joint_names(n)):
        _joint(robot, joint, "continuous", chassis, casters[i], xyz=swivel_mount(params, i), axis="0 0 1")
    wheels = interface.wheel_frame_names(n)
    for j, joint in enumerate(interface.wheel_joint_names(n)):
        _joint(robot, joint, "continuous", casters[j // 2], prefix + wheels[j], xyz=wheel_mount(params, j % 2),
               axis="0 1 0")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Write the URDF of the vehicle in a params file to standard output (``python -m asoc_ugv_sim.urdf``)."""
    parser = argparse.ArgumentParser(prog="python -m asoc_ugv_sim.urdf", description=main.__doc__)
    parser.add_argument("params", help="ROS 2 params YAML with the vehicle (e.g. config/asoc_ugv.yaml)")
    parser.add_argument("--prefix", default="", help="put before every link name (tf_frame_prefix)")
    args = parser.parse_args(argv)
    try:
        text = vehicle_urdf(load_vehicle_params(args.params), prefix=args.prefix)
    except (ParameterError, UrdfError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
