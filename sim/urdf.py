"""Generate ``sim/assets/ur5.urdf`` and ``sim/assets/table.urdf`` from the UR5 constants.

The URDF is derived from :mod:`armreflex.sim.kinematics` so that the DH model,
the collision capsules and the PyBullet model cannot drift apart. Regenerate
after changing a constant::

    python -m armreflex.sim.urdf

A test checks that the committed files equal the generator's output.

Modelling choices
-----------------
* Link frame ``j`` is the DH frame ``T_{j-1}`` rotated by the joint angle
  (see :mod:`armreflex.sim.kinematics`); joint ``j+1``'s origin is then
  ``xyz = (a_j, 0, d_j)``, ``rpy = (alpha_j, 0, 0)`` and every axis is z.
* Masses and centres of mass: Universal Robots' published UR5 figures.
* Inertias: the cylinder inertias of Universal Robots' ROS description
  (``ur_description``) for the shoulder, upper arm and forearm (the forearm
  scaled from that description's 2.275 kg to the published 2.33 kg). For the
  three wrist links that description uses a cylinder of radius 0.6 m (an
  inertia larger than the upper arm's); we keep its formula,
  ``I = m(3r² + h²)/12`` across and ``m r²/2`` along the axis, with the
  physical radius 0.06 m and h = 0.12 m.
* Collision and visual geometry: the capsules of
  :data:`~armreflex.sim.kinematics.LINK_CAPSULES`, a cylinder for the base.
* ``flange`` (DH frame 6) and ``tool0`` (coincident, no tool) are fixed
  frames with a negligible mass.
* The table is a separate fixed body (``table.urdf``): a slab whose top face
  is the world plane ``z = TABLE_TOP_Z``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from armreflex.common.files import write_atomic
from armreflex.sim import kinematics as kin

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
UR5_URDF = ASSETS_DIR / "ur5.urdf"
TABLE_URDF = ASSETS_DIR / "table.urdf"

TABLE_SIZE_M = (1.6, 1.6, 0.05)
TABLE_CENTRE_XY_M = (0.3, 0.0)

# (large, large, small) principal moments, kg m^2, small one about the link's long axis
_INERTIA = (
    (0.010267495893, 0.010267495893, 0.00666),
    (0.22689067591, 0.22689067591, 0.0151074),
    (0.049443313556 * 2.33 / 2.275, 0.049443313556 * 2.33 / 2.275, 0.004095 * 2.33 / 2.275),
)
# long axis of each link in its link frame (x for the two tubes, z otherwise)
_LONG_AXIS = ("z", "x", "x", "z", "z", "z")


def _cyl_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    across = m * (3 * r * r + h * h) / 12.0
    return across, across, m * r * r / 2.0


def _moments(link: int) -> tuple[float, float, float]:
    if link < 3:
        big, _, small = _INERTIA[link]
    else:
        big, _, small = _cyl_inertia(float(kin.LINK_MASS_KG[link]), 0.06, 0.12)
    if _LONG_AXIS[link] == "x":
        return small, big, big
    return big, big, small


def _fmt(*vals: float) -> str:
    return " ".join(f"{v:.9g}" if abs(v) > 1e-15 else "0" for v in vals)


def _dh_const(j: int) -> np.ndarray:
    """``Tz(d_j) Tx(a_j) Rx(alpha_j)``: link frame j → DH frame j."""
    ca, sa = math.cos(kin.DH_ALPHA[j]), math.sin(kin.DH_ALPHA[j])
    return np.array(
        [[1, 0, 0, kin.DH_A[j]], [0, ca, -sa, 0], [0, sa, ca, kin.DH_D[j]], [0, 0, 0, 1.0]]
    )


def _rpy_z_to(d: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw of a rotation taking +z onto the unit vector ``d``."""
    x, y, z = d
    pitch = math.atan2(math.hypot(x, y), z)
    yaw = math.atan2(y, x) if math.hypot(x, y) > 1e-12 else 0.0
    return 0.0, pitch, yaw


def _capsule_xml(p0: tuple, p1: tuple, r: float, tag: str) -> str:
    a, b = np.array(p0), np.array(p1)
    length = float(np.linalg.norm(b - a))
    mid = (a + b) / 2
    rpy = _rpy_z_to((b - a) / length) if length > 0 else (0.0, 0.0, 0.0)
    extra = '\n      <material name="grey"/>' if tag == "visual" else ""
    return (
        f"    <{tag}>\n"
        f'      <origin xyz="{_fmt(*mid)}" rpy="{_fmt(*rpy)}"/>\n'
        f'      <geometry><capsule radius="{r:.9g}" length="{length:.9g}"/></geometry>{extra}\n'
        f"    </{tag}>\n"
    )


def _link_xml(j: int) -> str:
    name = kin.LINK_NAMES[j]
    com = (_dh_const(j) @ np.append(kin.LINK_COM_DH[j], 1.0))[:3]
    ixx, iyy, izz = _moments(j)
    body = (
        f'  <link name="{name}">\n'
        "    <inertial>\n"
        f'      <origin xyz="{_fmt(*com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{kin.LINK_MASS_KG[j]:.9g}"/>\n'
        f'      <inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0"'
        f' izz="{izz:.9g}"/>\n'
        "    </inertial>\n"
    )
    for cap in kin.LINK_CAPSULES:
        if cap.link == j:
            body += _capsule_xml(cap.p0, cap.p1, cap.radius, "visual")
            body += _capsule_xml(cap.p0, cap.p1, cap.radius, "collision")
    return body + "  </link>\n"


def _joint_xml(j: int) -> str:
    parent = "base_link" if j == 0 else kin.LINK_NAMES[j - 1]
    if j == 0:
        xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    else:
        xyz, rpy = (kin.DH_A[j - 1], 0.0, kin.DH_D[j - 1]), (kin.DH_ALPHA[j - 1], 0.0, 0.0)
    return (
        f'  <joint name="{kin.JOINT_NAMES[j]}" type="revolute">\n'
        f'    <parent link="{parent}"/>\n'
        f'    <child link="{kin.LINK_NAMES[j]}"/>\n'
        f'    <origin xyz="{_fmt(*xyz)}" rpy="{_fmt(*rpy)}"/>\n'
        '    <axis xyz="0 0 1"/>\n'
        f'    <limit lower="{kin.JOINT_LOWER[j]:.9g}" upper="{kin.JOINT_UPPER[j]:.9g}" '
        f'effort="{kin.EFFORT_LIMIT_NM[j]:.9g}" velocity="{kin.VELOCITY_LIMIT_RADPS[j]:.9g}"/>\n'
        '    <dynamics damping="0" friction="0"/>\n'
        "  </joint>\n"
    )


_TINY_INERTIAL = (
    "    <inertial>\n"
    '      <mass value="0.001"/>\n'
    '      <inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/>\n'
    "    </inertial>\n"
)


def ur5_urdf() -> str:
    """The UR5 URDF text.

    Returns
    -------
    str
    """
    h, r = kin.BASE_HEIGHT_M, kin.BASE_RADIUS_M
    out = (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by `python -m armreflex.sim.urdf` from armreflex.sim.kinematics;"
        " do not edit by hand. -->\n"
        '<robot name="ur5">\n'
        '  <material name="grey"><color rgba="0.7 0.7 0.72 1"/></material>\n'
        '  <material name="blue"><color rgba="0.25 0.4 0.7 1"/></material>\n'
        '  <link name="base_link">\n'
        "    <inertial>\n"
        '      <origin xyz="0 0 0.03" rpy="0 0 0"/>\n'
        '      <mass value="4"/>\n'
        '      <inertia ixx="0.00443333156" ixy="0" ixz="0" iyy="0.00443333156" iyz="0"'
        ' izz="0.0072"/>\n'
        "    </inertial>\n"
    )
    for tag in ("visual", "collision"):
        mat = '\n      <material name="blue"/>' if tag == "visual" else ""
        out += (
            f"    <{tag}>\n"
            f'      <origin xyz="0 0 {h / 2:.9g}" rpy="0 0 0"/>\n'
            f'      <geometry><cylinder radius="{r:.9g}" length="{h:.9g}"/></geometry>{mat}\n'
            f"    </{tag}>\n"
        )
    out += "  </link>\n"
    for j in range(6):
        out += _joint_xml(j) + _link_xml(j)
    out += (
        '  <joint name="flange_joint" type="fixed">\n'
        '    <parent link="wrist_3_link"/>\n    <child link="flange"/>\n'
        f'    <origin xyz="0 0 {kin.DH_D[5]:.9g}" rpy="0 0 0"/>\n'
        "  </joint>\n"
        f'  <link name="flange">\n{_TINY_INERTIAL}  </link>\n'
        '  <joint name="tool0_joint" type="fixed">\n'
        '    <parent link="flange"/>\n    <child link="tool0"/>\n'
        '    <origin xyz="0 0 0" rpy="0 0 0"/>\n'
        "  </joint>\n"
        f'  <link name="tool0">\n{_TINY_INERTIAL}  </link>\n'
        "</robot>\n"
    )
    return out


def table_urdf() -> str:
    """The table URDF text: a static slab whose top face is ``z = TABLE_TOP_Z``."""
    sx, sy, sz = TABLE_SIZE_M
    cx, cy = TABLE_CENTRE_XY_M
    cz = kin.TABLE_TOP_Z - sz / 2
    geo = f'<geometry><box size="{_fmt(sx, sy, sz)}"/></geometry>'
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by `python -m armreflex.sim.urdf`; do not edit by hand. -->\n"
        '<robot name="table">\n'
        '  <link name="table">\n'
        '    <inertial><mass value="0"/>'
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>\n'
        f'    <visual><origin xyz="{_fmt(cx, cy, cz)}"/>{geo}'
        '<material name="wood"><color rgba="0.75 0.6 0.45 1"/></material></visual>\n'
        f'    <collision><origin xyz="{_fmt(cx, cy, cz)}"/>{geo}</collision>\n'
        "  </link>\n"
        "</robot>\n"
    )




def write_assets() -> None:
    """(Re)write ``ur5.urdf`` and ``table.urdf`` under ``sim/assets``."""
    ASSETS_DIR.mkdir(exist_ok=True)
    write_atomic(UR5_URDF, ur5_urdf())
    write_atomic(TABLE_URDF, table_urdf())


if __name__ == "__main__":
    write_assets()
