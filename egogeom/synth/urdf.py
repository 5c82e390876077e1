"""The shipped humanoid URDF of ``pybullet_data``: read, parsed, and written back for FK.

``humanoid/humanoid.urdf`` is authored at 4x scale (:data:`URDF_SCALE`), uses pybullet's
non-standard ``spherical`` joints (which pytorch-kinematics rejects), ends with a NUL byte and
keeps its shape only in ``<collision>`` tags (spheres, capsules, boxes), which pytorch-kinematics
ignores. :func:`parse_urdf` reads its joints (:class:`JointSpec`) and collision shapes
(:class:`Primitive`) at the authored scale; :func:`kinematic_urdf` writes joints (scaled per actor
by :func:`~egogeom.synth.humanoid.humanoid_model`) as a kinematic-only URDF where every spherical
joint becomes three revolute joints ``<name>_x``, ``<name>_y``, ``<name>_z`` chained through
massless links (rotation ``Rx(a) @ Ry(b) @ Rz(c)``), whose angles :func:`quat_to_euler_xyz`
computes from a clip's quaternion.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom.synth.extra import require

__all__ = [
    "URDF_SCALE",
    "Primitive",
    "JointSpec",
    "urdf_path",
    "read_urdf",
    "parse_urdf",
    "kinematic_urdf",
    "quat_to_euler_xyz",
]

#: The URDF is authored at 4x scale (its humanoid is loaded at 0.25).
URDF_SCALE = 0.25


def urdf_path() -> Path:
    """Path of the shipped ``pybullet_data/humanoid/humanoid.urdf`` (needs the pybullet wheel)."""
    pybullet_data = require("pybullet_data")
    return Path(pybullet_data.getDataPath()) / "humanoid" / "humanoid.urdf"


@functools.lru_cache(maxsize=1)
def read_urdf() -> str:
    """The shipped URDF as text without its trailing NUL byte (XML parsers reject it)."""
    return urdf_path().read_text(encoding="utf-8", errors="strict").replace("\x00", "").strip()


def _floats(text: str | None, n: int) -> tuple[float, ...]:
    values = tuple(float(v) for v in (text or " ".join(["0"] * n)).split())
    if len(values) != n:
        raise ValueError(f"humanoid.urdf: expected {n} numbers, got {text!r}")
    return values


def _vec3(text: str | None) -> tuple[float, float, float]:
    x, y, z = _floats(text, 3)
    return (x, y, z)


def _attr(element: ET.Element | None, key: str, what: str) -> str:
    """Attribute ``key`` of ``element``; a clear error when either is missing."""
    if element is None:
        raise ValueError(f"humanoid.urdf: {what} is missing")
    value = element.get(key)
    if value is None:
        raise ValueError(f"humanoid.urdf: {what} has no {key!r} attribute")
    return value


def _rpy_matrix(rpy: tuple[float, ...]) -> np.ndarray:
    # URDF: fixed-axis roll, pitch, yaw -> R = Rz(yaw) Ry(pitch) Rx(roll).
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class Primitive:
    """One collision shape, in its link's frame (metres, already scaled).

    ``kind`` "sphere": ``radius``; "capsule": a cylinder of half length ``half_length`` along
    ``rotation[:, 2]`` capped by hemispheres of ``radius`` (pybullet's capsule ``length`` is the
    cylinder only); "box": ``half_extents`` along the columns of ``rotation``.
    """

    link: str
    kind: Literal["sphere", "capsule", "box"]
    centre: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...] = (
        (1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, 1.0),
    )
    radius: float = 0.0
    half_length: float = 0.0
    half_extents: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""

    @property
    def axis(self) -> tuple[float, float, float]:
        """The capsule's (or box's third) axis in the link frame."""
        r = self.rotation
        return (r[0][2], r[1][2], r[2][2])


@dataclass(frozen=True)
class JointSpec:
    """One URDF joint: its type, parent and child links, origin in the parent link's frame
    (no rotation: the humanoid's joints have none) and axis."""

    name: str
    kind: str  # "fixed" | "spherical" | "revolute"
    parent: str
    child: str
    origin: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)


@functools.lru_cache(maxsize=1)
def parse_urdf() -> tuple[tuple[JointSpec, ...], tuple[Primitive, ...]]:
    """Joints and collision primitives of the shipped URDF at its authored (4x) scale."""
    root = ET.fromstring(read_urdf())
    prims = []
    for link in root.findall("link"):
        for col in link.findall("collision"):
            link_name = _attr(link, "name", "a <link> with a collision")
            org = col.find("origin")
            xyz = _vec3(org.get("xyz") if org is not None else None)
            rot = _rpy_matrix(_floats(org.get("rpy") if org is not None else None, 3))
            geo = col.find("geometry")
            if geo is None or len(geo) != 1:
                raise ValueError(
                    f"humanoid.urdf: link {link_name!r} has no single collision geometry"
                )
            g = geo[0]
            rot_t = tuple((float(a), float(b), float(c)) for a, b, c in rot)
            what = f"the {g.tag} of link {link_name!r}"
            if g.tag == "sphere":
                prims.append(
                    Primitive(
                        kind="sphere",
                        radius=float(_attr(g, "radius", what)),
                        link=link_name,
                        centre=xyz,
                        rotation=rot_t,
                        name=link_name,
                    )
                )
            elif g.tag == "capsule":
                prims.append(
                    Primitive(
                        kind="capsule",
                        radius=float(_attr(g, "radius", what)),
                        half_length=0.5 * float(_attr(g, "length", what)),
                        link=link_name,
                        centre=xyz,
                        rotation=rot_t,
                        name=link_name,
                    )
                )
            elif g.tag == "box":
                sx, sy, sz = _vec3(g.get("size"))
                prims.append(
                    Primitive(
                        kind="box",
                        half_extents=(0.5 * sx, 0.5 * sy, 0.5 * sz),
                        link=link_name,
                        centre=xyz,
                        rotation=rot_t,
                        name=link_name,
                    )
                )
            else:
                raise ValueError(f"humanoid.urdf: unsupported collision geometry {g.tag!r}")
    joints = []
    for j in root.findall("joint"):
        org = j.find("origin")
        ax = j.find("axis")
        joint_name = _attr(j, "name", "a <joint>")
        what = f"joint {joint_name!r}"
        joints.append(
            JointSpec(
                name=joint_name,
                kind=_attr(j, "type", what),
                parent=_attr(j.find("parent"), "link", f"the <parent> of {what}"),
                child=_attr(j.find("child"), "link", f"the <child> of {what}"),
                origin=_vec3(org.get("xyz") if org is not None else None),
                axis=_vec3(ax.get("xyz") if ax is not None else None)
                if ax is not None
                else (0.0, 0.0, 1.0),
            )
        )
    return tuple(joints), tuple(prims)


def kinematic_urdf(joints: Sequence[JointSpec]) -> str:
    """A kinematic-only URDF of ``joints`` for pytorch-kinematics (spherical -> 3 revolute).

    Each spherical joint ``j`` becomes ``j_x`` (parent -> massless ``j__x``, at the original
    origin, axis x), ``j_y`` (``j__x`` -> ``j__y``, axis y) and ``j_z`` (``j__y`` -> child, axis
    z): the child's rotation is ``Rx(a) Ry(b) Rz(c)``. Revolute joints become ``continuous`` so
    that no limit clamps a clip's angle. No inertia or geometry is written.
    """
    lines = ['<?xml version="1.0"?>', '<robot name="egogeom_humanoid">', '  <link name="base"/>']
    links = {"base"}

    def link(name: str) -> None:
        if name not in links:
            lines.append(f'  <link name="{name}"/>')
            links.add(name)

    def joint(
        name: str,
        kind: str,
        parent: str,
        child: str,
        xyz: tuple[float, ...],
        axis: tuple[float, ...] | None,
    ) -> None:
        link(child)
        lines.append(f'  <joint name="{name}" type="{kind}">')
        lines.append(f'    <parent link="{parent}"/>\n    <child link="{child}"/>')
        lines.append(f'    <origin xyz="{xyz[0]!r} {xyz[1]!r} {xyz[2]!r}" rpy="0 0 0"/>')
        if axis is not None:
            lines.append(f'    <axis xyz="{axis[0]!r} {axis[1]!r} {axis[2]!r}"/>')
        lines.append("  </joint>")

    for j in joints:
        if j.kind == "spherical":
            joint(f"{j.name}_x", "continuous", j.parent, f"{j.name}__x", j.origin, (1.0, 0.0, 0.0))
            joint(
                f"{j.name}_y",
                "continuous",
                f"{j.name}__x",
                f"{j.name}__y",
                (0.0, 0.0, 0.0),
                (0.0, 1.0, 0.0),
            )
            joint(
                f"{j.name}_z",
                "continuous",
                f"{j.name}__y",
                j.child,
                (0.0, 0.0, 0.0),
                (0.0, 0.0, 1.0),
            )
        elif j.kind == "revolute":
            joint(j.name, "continuous", j.parent, j.child, j.origin, j.axis)
        elif j.kind == "fixed":
            joint(j.name, "fixed", j.parent, j.child, j.origin, None)
        else:
            raise ValueError(f"humanoid.urdf: unsupported joint type {j.kind!r} ({j.name})")
    lines.append("</robot>")
    return "\n".join(lines)


def quat_to_euler_xyz(q: Tensor) -> Tensor:
    """Intrinsic XYZ angles (a, b, c) with ``R(q) = Rx(a) @ Ry(b) @ Rz(c)``.

    q: (..., 4) w, x, y, z -> (..., 3). Computed in float64 and cast back. At gimbal lock
    (|b| = 90 deg) only a ± c is defined: c is set to 0 there and a carries the whole rotation,
    so ``Rx(a) Ry(b) Rz(c)`` still reproduces R exactly.
    """
    r = se3.quaternion_to_matrix(q.to(torch.float64))
    r00, r01, r02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    r11, r12, r21, r22 = r[..., 1, 1], r[..., 1, 2], r[..., 2, 1], r[..., 2, 2]
    cb = torch.sqrt(r00 * r00 + r01 * r01)
    b = torch.atan2(r02, cb)
    locked = cb < 1e-9
    a = torch.where(locked, torch.atan2(r21, r11), torch.atan2(-r12, r22))
    c = torch.where(locked, torch.zeros_like(cb), torch.atan2(-r01, r00))
    return torch.stack([a, b, c], dim=-1).to(q.dtype)
