"""The DeepMimic humanoid of ``pybullet_data``: per-actor body, URDF conversion and batched FK.

The shipped ``humanoid/humanoid.urdf`` is authored at 4x scale, uses pybullet's non-standard
``spherical`` joints (which pytorch-kinematics rejects), ends with a NUL byte and keeps its shape
only in ``<collision>`` tags (spheres, capsules, boxes), which pytorch-kinematics ignores. This
module parses the file itself, scales it per :class:`Actor` (0.25 x actor scale x per-segment
proportions), writes a kinematic-only URDF where every spherical joint becomes three revolute
joints ``<name>_x``, ``<name>_y``, ``<name>_z`` chained through massless links (rotation
``Rx(a) @ Ry(b) @ Rz(c)``, an intrinsic XYZ decomposition of the clip's quaternion), and runs
pytorch-kinematics forward kinematics batched over all frames of a motion.

Body frame axes (every link, at rest, and the world of the clips): **+x forward** (the face and
the toes point along +x), **+y up**, **+z to the body's right** (right hip at +z). Knees bend by a
negative angle about +z, elbows by a positive one.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
import torch
from torch import Tensor

if TYPE_CHECKING:  # pragma: no cover
    pass

__all__ = [
    "LINK_NAMES",
    "JOINT_NAMES",
    "SPHERICAL_JOINTS",
    "HINGE_JOINTS",
    "PARTS",
    "URDF_SCALE",
    "Actor",
    "sample_actor",
    "Primitive",
    "HumanoidModel",
    "humanoid_model",
    "humanoid_urdf",
    "urdf_path",
    "read_urdf",
    "quat_to_euler_xyz",
    "two_bone_ik",
    "HeadPose",
    "HumanoidFK",
    "PoseSequence",
]

#: The URDF is authored at 4x scale (its humanoid is loaded at 0.25).
URDF_SCALE = 0.25

#: Links whose world transforms :meth:`HumanoidFK.link_transforms` returns, in this order.
LINK_NAMES: tuple[str, ...] = (
    "root",
    "chest",
    "neck",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
)

#: The 12 driven joints in DeepMimic clip order (a joint is named after its child link).
JOINT_NAMES: tuple[str, ...] = (
    "chest",
    "neck",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_shoulder",
    "right_elbow",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_shoulder",
    "left_elbow",
)
SPHERICAL_JOINTS = frozenset(
    {
        "chest",
        "neck",
        "right_hip",
        "right_ankle",
        "right_shoulder",
        "left_hip",
        "left_ankle",
        "left_shoulder",
    }
)
#: Revolute joints about the link's +z axis (the clip stores one angle for each).
HINGE_JOINTS = frozenset({"right_knee", "right_elbow", "left_knee", "left_elbow"})

#: Clothing parts an :class:`Actor` palette colours, in palette order.
PARTS: tuple[str, ...] = ("skin", "hair", "top", "sleeve", "forearm", "bottom", "shin", "shoes")

_MISSING_SYNTH = 'the synthetic data generator needs its extra: pip install -e ".[synth]"'


def _require(module: str) -> Any:
    """Imports an optional dependency of the ``synth`` extra or fails naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(f"{module} is missing; {_MISSING_SYNTH}") from err


# ----------------------------------------------------------------------------------------------
# Actors


_SKIN_TONES = np.array(
    [
        [0.96, 0.80, 0.69],
        [0.89, 0.69, 0.56],
        [0.78, 0.57, 0.44],
        [0.60, 0.42, 0.30],
        [0.42, 0.28, 0.20],
        [0.30, 0.20, 0.14],
    ]
)
_HAIR_TONES = np.array(
    [
        [0.08, 0.06, 0.05],
        [0.25, 0.16, 0.09],
        [0.50, 0.35, 0.20],
        [0.80, 0.68, 0.45],
        [0.55, 0.55, 0.55],
    ]
)

_DEFAULT_PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.89, 0.69, 0.56),  # skin
    (0.25, 0.16, 0.09),  # hair
    (0.20, 0.35, 0.65),  # top
    (0.20, 0.35, 0.65),  # sleeve
    (0.89, 0.69, 0.56),  # forearm (short sleeves)
    (0.15, 0.15, 0.20),  # bottom
    (0.15, 0.15, 0.20),  # shin (long trousers)
    (0.10, 0.10, 0.10),  # shoes
)


@dataclass(frozen=True)
class Actor:
    """One synthetic person: body size, proportions and clothing colours.

    ``scale`` multiplies the whole body (1.0 = the shipped humanoid, 1.62 m tall). ``leg``,
    ``arm``, ``torso`` stretch those segments' lengths, ``width`` the hip and shoulder spacing,
    ``girth`` every radius and the boxes' thickness. ``palette`` holds one RGB colour in [0, 1]
    per entry of :data:`PARTS`; ``seed`` drives anything else per actor (e.g. head motion style).
    """

    id: int = 0
    scale: float = 1.0
    leg: float = 1.0
    arm: float = 1.0
    torso: float = 1.0
    width: float = 1.0
    girth: float = 1.0
    palette: tuple[tuple[float, float, float], ...] = _DEFAULT_PALETTE
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("scale", "leg", "arm", "torso", "width", "girth"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.3 < value < 3.0):
                raise ValueError(
                    f"Actor.{name}: expected a finite factor in (0.3, 3), got {value!r}"
                )
        if len(self.palette) != len(PARTS) or any(len(c) != 3 for c in self.palette):
            raise ValueError(
                f"Actor.palette: expected {len(PARTS)} RGB triples ({', '.join(PARTS)}), "
                f"got {self.palette!r}"
            )

    def colour(self, part: str) -> tuple[float, float, float]:
        """RGB in [0, 1] of a clothing part (one of :data:`PARTS`)."""
        return self.palette[PARTS.index(part)]

    @property
    def height(self) -> float:
        """Standing height in metres (top of the head above the sole), rest pose."""
        return humanoid_model(self).standing_height


def _random_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    # Clothing: mostly muted colours, some saturated, never pure black/white (shading needs range).
    import colorsys

    h = rng.uniform(0.0, 1.0)
    s = rng.choice([rng.uniform(0.05, 0.25), rng.uniform(0.35, 0.8)])
    v = rng.uniform(0.2, 0.85)
    r, g, b = colorsys.hsv_to_rgb(h, s, v)
    return (float(r), float(g), float(b))


def sample_actor(rng: np.random.Generator | int, actor_id: int) -> Actor:
    """Draws a random actor: scale in [0.85, 1.15], proportions within ±6 %, clothing colours.

    ``rng`` is a ``numpy.random.Generator`` (or an int seed). The same generator state and id
    give the same actor.
    """
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    scale = float(rng.uniform(0.85, 1.15))
    leg, arm, torso = (float(v) for v in rng.uniform(0.94, 1.06, size=3))
    width = float(rng.uniform(0.95, 1.08))
    girth = float(rng.uniform(0.9, 1.15))
    skin_r, skin_g, skin_b = np.clip(
        _SKIN_TONES[rng.integers(len(_SKIN_TONES))] * rng.uniform(0.95, 1.05), 0.0, 1.0
    )
    skin = (float(skin_r), float(skin_g), float(skin_b))
    hair_r, hair_g, hair_b = _HAIR_TONES[rng.integers(len(_HAIR_TONES))]
    hair = (float(hair_r), float(hair_g), float(hair_b))
    top = _random_colour(rng)
    bottom = _random_colour(rng)
    shoes = _random_colour(rng)
    short_sleeves = bool(rng.random() < 0.5)
    sleeveless = bool(rng.random() < 0.15)
    shorts = bool(rng.random() < 0.3)
    palette = (
        skin,
        hair,
        top,
        skin if sleeveless else top,
        skin if (short_sleeves or sleeveless) else top,
        bottom,
        skin if shorts else bottom,
        shoes,
    )
    return Actor(
        id=int(actor_id),
        scale=scale,
        leg=leg,
        arm=arm,
        torso=torso,
        width=width,
        girth=girth,
        palette=palette,
        seed=int(rng.integers(2**31 - 1)),
    )


# ----------------------------------------------------------------------------------------------
# The URDF, parsed and scaled


def urdf_path() -> Path:
    """Path of the shipped ``pybullet_data/humanoid/humanoid.urdf`` (needs the pybullet wheel)."""
    try:
        import pybullet_data
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(f"pybullet_data is missing; {_MISSING_SYNTH}") from err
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
class _JointSpec:
    name: str
    kind: str  # "fixed" | "spherical" | "revolute"
    parent: str
    child: str
    origin: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class HumanoidModel:
    """The humanoid of one actor: joint offsets (parent link frame) and collision primitives."""

    joints: tuple[_JointSpec, ...]
    primitives: tuple[Primitive, ...]
    actor: Actor = field(default_factory=Actor)
    fillers: tuple[Primitive, ...] = ()

    @property
    def all_primitives(self) -> tuple[Primitive, ...]:
        """Collision primitives followed by the fillers (the visible body)."""
        return self.primitives + self.fillers

    def joint(self, name: str) -> _JointSpec:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)

    def primitive(self, link: str) -> Primitive:
        for p in self.primitives:
            if p.link == link:
                return p
        raise KeyError(link)

    @property
    def head_centre(self) -> tuple[float, float, float]:
        """Head sphere centre in the ``neck`` link frame."""
        return self.primitive("neck").centre

    @property
    def head_radius(self) -> float:
        return self.primitive("neck").radius

    @property
    def standing_height(self) -> float:
        """Sole to top of head with every joint at rest (legs straight)."""
        up = 0.0
        for name in ("chest", "neck"):
            up += self.joint(name).origin[1]
        up += self.head_centre[1] + self.head_radius
        down = -(self.joint("right_knee").origin[1] + self.joint("right_ankle").origin[1])
        foot = self.primitive("right_ankle")
        down += -(foot.centre[1] - foot.half_extents[1])
        return up + down


@functools.lru_cache(maxsize=1)
def _parse_urdf() -> tuple[tuple[_JointSpec, ...], tuple[Primitive, ...]]:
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
            _JointSpec(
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


# Which proportion factor stretches the offset *to* each joint's child and that child's shape.
_LENGTH_FACTOR = {
    "chest": "torso",
    "neck": "torso",
    "right_knee": "leg",
    "left_knee": "leg",
    "right_ankle": "leg",
    "left_ankle": "leg",
    "right_elbow": "arm",
    "left_elbow": "arm",
    "right_wrist": "arm",
    "left_wrist": "arm",
}
_SHAPE_FACTOR = {
    "right_hip": "leg",
    "left_hip": "leg",
    "right_knee": "leg",
    "left_knee": "leg",
    "right_shoulder": "arm",
    "left_shoulder": "arm",
    "right_elbow": "arm",
    "left_elbow": "arm",
}


@functools.lru_cache(maxsize=256)
def humanoid_model(actor: Actor | None = None) -> HumanoidModel:
    """The humanoid scaled for ``actor`` (default: the shipped body at 0.25, 1.62 m tall).

    Segment lengths (joint offsets along the bone and capsule lengths/centres) stretch by the
    actor's ``leg``/``arm``/``torso`` factors, hip and shoulder spacing by ``width``, radii and
    box thickness by ``girth``; everything by ``0.25 * scale``.
    """
    actor = actor or Actor()
    joints, prims = _parse_urdf()
    s = URDF_SCALE * actor.scale
    out_joints = []
    for j in joints:
        x, y, z = (s * v for v in j.origin)
        f = getattr(actor, _LENGTH_FACTOR[j.child]) if j.child in _LENGTH_FACTOR else 1.0
        if j.name in ("right_hip", "left_hip", "right_shoulder", "left_shoulder"):
            z *= actor.width
            if "shoulder" in j.name:
                y *= actor.torso  # shoulders sit on the chest: follow its length
        else:
            x, y, z = x * f, y * f, z * f
        kind = "revolute" if j.kind == "revolute" else j.kind
        out_joints.append(_JointSpec(j.name, kind, j.parent, j.child, (x, y, z), j.axis))
    out_prims = []
    for p in prims:
        f = getattr(actor, _SHAPE_FACTOR[p.link]) if p.link in _SHAPE_FACTOR else 1.0
        if p.link in ("root", "chest", "neck"):
            f = actor.torso if p.link != "neck" else 1.0
        c0, c1, c2 = p.centre
        centre = (s * f * c0, s * f * c1, s * f * c2)
        if p.kind == "box":  # the feet: length with scale, thickness/width with girth too
            he = (
                s * p.half_extents[0],
                s * actor.girth * p.half_extents[1],
                s * actor.girth * p.half_extents[2],
            )
            # keep the sole where it was relative to the ankle when the box gets thicker
            cy = s * p.centre[1] - (he[1] - s * p.half_extents[1])
            centre = (s * p.centre[0], cy, s * p.centre[2])
            out_prims.append(
                Primitive(p.link, "box", centre, p.rotation, half_extents=he, name=p.name)
            )
            continue
        radius = s * actor.girth * p.radius
        if p.link == "neck":  # the head does not get fatter with the body
            radius = s * p.radius
        out_prims.append(
            Primitive(
                p.link,
                p.kind,
                centre,
                p.rotation,
                radius=radius,
                half_length=s * f * p.half_length,
                name=p.name,
            )
        )
    model = HumanoidModel(tuple(out_joints), tuple(out_prims), actor)
    return replace(model, fillers=_fillers(model))


_Y_AXIS = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))  # capsule axis (3rd column) along +y
_Z_AXIS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # capsule axis along +z


def _fillers(m: HumanoidModel) -> tuple[Primitive, ...]:
    """Capsules that close the physics humanoid's gaps (waist, belly, pelvis, shoulders, neck).

    The collision shapes leave a hand-wide gap between pelvis and chest spheres, float the arms
    beside the chest and the head above it; a body seen from a head camera needs them closed.
    Each filler is rigid in one link and sized from that actor's own shapes.
    """
    root, chest, head = m.primitive("root"), m.primitive("chest"), m.primitive("neck")
    thigh, arm = m.primitive("right_hip"), m.primitive("right_shoulder")
    chest_y = m.joint("chest").origin[1]
    hip_z = abs(m.joint("right_hip").origin[2])
    sh = m.joint("right_shoulder").origin
    top = 0.85 * chest_y
    out = [
        Primitive(
            "root",
            "capsule",
            (0.0, 0.5 * (root.centre[1] + top), 0.0),
            _Y_AXIS,
            radius=0.92 * root.radius,
            half_length=0.5 * (top - root.centre[1]),
            name="waist",
        ),
        Primitive(
            "chest",
            "capsule",
            (0.0, 0.5 * chest.centre[1], 0.0),
            _Y_AXIS,
            radius=0.85 * chest.radius,
            half_length=0.5 * chest.centre[1],
            name="belly",
        ),
        Primitive(
            "root",
            "capsule",
            (0.0, 0.15 * thigh.radius, 0.0),
            _Z_AXIS,
            radius=0.9 * thigh.radius,
            half_length=0.7 * hip_z,
            name="pelvis",
        ),
        Primitive(
            "chest",
            "capsule",
            (0.6 * sh[0], sh[1] - 0.35 * arm.radius, 0.0),
            _Z_AXIS,
            radius=arm.radius,
            half_length=max(abs(sh[2]) - 0.6 * arm.radius, 1e-3),
            name="clavicle",
        ),
    ]
    neck_top = head.centre[1] - 0.6 * head.radius
    out.append(
        Primitive(
            "neck",
            "capsule",
            (0.0, 0.5 * neck_top, 0.0),
            _Y_AXIS,
            radius=0.4 * head.radius,
            half_length=0.5 * neck_top,
            name="neck",
        )
    )
    return tuple(out)


def humanoid_urdf(model: HumanoidModel | Actor | None = None) -> str:
    """A kinematic-only URDF pytorch-kinematics accepts (spherical -> 3 revolute joints).

    Each spherical joint ``j`` becomes ``j_x`` (parent -> massless ``j__x``, at the original
    origin, axis x), ``j_y`` (``j__x`` -> ``j__y``, axis y) and ``j_z`` (``j__y`` -> child, axis
    z): the child's rotation is ``Rx(a) Ry(b) Rz(c)``. Revolute joints become ``continuous`` so
    that no limit clamps a clip's angle. No inertia or geometry is written.
    """
    if not isinstance(model, HumanoidModel):
        model = humanoid_model(model)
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

    for j in model.joints:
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


# ----------------------------------------------------------------------------------------------
# Rotation helpers (quaternions w, x, y, z as DeepMimic stores them)


def _quat_to_matrix(q: Tensor) -> Tensor:
    """q: (..., 4) w, x, y, z (normalised here) -> (..., 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def quat_to_euler_xyz(q: Tensor) -> Tensor:
    """Intrinsic XYZ angles (a, b, c) with ``R(q) = Rx(a) @ Ry(b) @ Rz(c)``.

    q: (..., 4) w, x, y, z -> (..., 3). Computed in float64 and cast back. At gimbal lock
    (|b| = 90 deg) only a ± c is defined: c is set to 0 there and a carries the whole rotation,
    so ``Rx(a) Ry(b) Rz(c)`` still reproduces R exactly.
    """
    r = _quat_to_matrix(q.to(torch.float64))
    r00, r01, r02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    r11, r12, r21, r22 = r[..., 1, 1], r[..., 1, 2], r[..., 2, 1], r[..., 2, 2]
    cb = torch.sqrt(r00 * r00 + r01 * r01)
    b = torch.atan2(r02, cb)
    locked = cb < 1e-9
    a = torch.where(locked, torch.atan2(r21, r11), torch.atan2(-r12, r22))
    c = torch.where(locked, torch.zeros_like(cb), torch.atan2(-r01, r00))
    return torch.stack([a, b, c], dim=-1).to(q.dtype)


def _hinge_angle(q: Tensor) -> Tensor:
    """Angle about +z of a rotation stored as a quaternion (the twist about z)."""
    return 2.0 * torch.atan2(q[..., 3], q[..., 0])


def _matrix_to_quat(R: Tensor) -> Tensor:
    """(..., 3, 3) rotation -> (..., 4) w, x, y, z with w >= 0 (Shepperd: largest pivot)."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    # four candidate (unnormalised) quaternions, each well conditioned where its pivot is large
    cands = torch.stack(
        [
            torch.stack(
                [
                    1 + tr,
                    R[..., 2, 1] - R[..., 1, 2],
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    R[..., 2, 1] - R[..., 1, 2],
                    1 + m00 - m11 - m22,
                    R[..., 0, 1] + R[..., 1, 0],
                    R[..., 0, 2] + R[..., 2, 0],
                ],
                -1,
            ),
            torch.stack(
                [
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 0, 1] + R[..., 1, 0],
                    1 - m00 + m11 - m22,
                    R[..., 1, 2] + R[..., 2, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    R[..., 1, 0] - R[..., 0, 1],
                    R[..., 0, 2] + R[..., 2, 0],
                    R[..., 1, 2] + R[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        -2,
    )  # (..., 4, 4)
    pivot = torch.stack([tr, m00, m11, m22], -1).argmax(-1)
    q = torch.gather(cands, -2, pivot[..., None, None].expand(*pivot.shape, 1, 4))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[..., :1] < 0, -q, q)


def _unit(v: Tensor, eps: float = 1e-12) -> Tensor:
    n = v.norm(dim=-1, keepdim=True)
    return v / torch.where(n > eps, n, torch.ones_like(n))


def two_bone_ik(
    root: Tensor,
    axis: Tensor,
    target: Tensor,
    upper: float | Tensor,
    lower: float | Tensor,
    bend: float | Tensor = -1.0,
    softness: float = 0.002,
) -> tuple[Tensor, Tensor, Tensor]:
    """Analytic two-bone IK in the form :class:`HumanoidFK` uses for a leg (or an arm).

    The upper link sits at ``root``; its bone runs ``upper`` metres along its own -y to a hinge
    about its own +z (the knee), whose link's bone runs ``lower`` metres along -y to the end
    (the ankle). Solves for the upper link's world rotation and the hinge angle that put the
    end on ``target``, keeping the hinge axis (the swivel plane's normal) as close as possible
    to ``axis``: the new axis is ``axis`` minus its component along root -> target.

    root, axis, target: (..., 3) world (``axis`` need not be unit); upper, lower: bone lengths;
    bend: sign of the hinge angle, (...) or a float (knees bend negative about +z);
    softness: the last ``softness`` fraction of the full reach ``upper + lower`` is soft
    ("soft IK"): a distance d past ``a = (1 - softness) reach`` is solved as
    ``a + softness reach (1 - exp(-(d - a) / (softness reach)))``, so the knee never snaps
    straight (where the swivel plane is undefined and the angle has infinite gain) and the end
    falls short by at most ~0.4 ``softness reach`` while the target is within reach; 0 clamps
    hard at full extension. Distances under ``|upper - lower|`` are clamped up to it.
    Returns ``R_world_upper`` (..., 3, 3), the hinge angle (...) and ``reached`` (...) bool:
    whether the end lands exactly on ``target`` (False in the soft zone or beyond).
    """
    dtype = root.dtype
    L1 = torch.as_tensor(upper, dtype=dtype, device=root.device)
    L2 = torch.as_tensor(lower, dtype=dtype, device=root.device)
    bend = torch.as_tensor(bend, dtype=dtype, device=root.device)
    d = target - root
    dist = d.norm(dim=-1)
    lo = (L1 - L2).abs() * 1.001 + 1e-6
    full = L1 + L2
    a = (1.0 - softness) * full
    if softness > 0:
        over = ((dist - a) / (softness * full)).clamp_min(0.0)
        D = torch.where(dist > a, a + softness * full * (1.0 - torch.exp(-over)), dist)
    else:
        D = dist.clamp(max=full)
    reached = (dist >= lo) & (dist <= a)
    D = D.clamp(min=lo)
    c = ((D * D - L1 * L1 - L2 * L2) / (2 * L1 * L2)).clamp(-1.0, 1.0)
    theta = torch.where(bend > 0, 1.0, -1.0) * torch.acos(c)
    # swivel plane: the given axis with its component along the leg removed
    e1 = _unit(d)
    n = axis - (axis * e1).sum(-1, keepdim=True) * e1
    # degenerate (axis along the leg): any normal; cross with whichever world axis is less parallel
    ex = torch.zeros_like(e1)
    ex[..., 0] = 1.0
    ey = torch.zeros_like(e1)
    ey[..., 1] = 1.0
    alt = torch.where(
        (e1[..., :1].abs() < 0.9), torch.cross(e1, ex, dim=-1), torch.cross(e1, ey, dim=-1)
    )
    n = _unit(torch.where(n.norm(dim=-1, keepdim=True) > 1e-9, n, alt))
    e2 = torch.cross(n, e1, dim=-1)
    E = torch.stack([e1, e2, n], dim=-1)  # columns
    # the same frame in the upper link: end at (L2 sin t, -L1 - L2 cos t, 0), hinge axis +z
    f = torch.stack(
        [L2 * torch.sin(theta), -L1 - L2 * torch.cos(theta), torch.zeros_like(theta)], -1
    )
    f1 = _unit(f)  # (its norm is D up to rounding; normalised so R stays a rotation)
    f3 = torch.zeros_like(f1)
    f3[..., 2] = 1.0
    f2 = torch.cross(f3, f1, dim=-1)
    F = torch.stack([f1, f2, f3], dim=-1)
    return E @ F.transpose(-1, -2), theta, reached


# ----------------------------------------------------------------------------------------------
# Forward kinematics


class PoseSequence(Protocol):
    """What FK reads from a :class:`~egogeom.synth.motion.Clip` or ``Motion``."""

    root_pos: Tensor  # (T, 3) metres, world (y up)
    root_rot: Tensor  # (T, 4) w, x, y, z: T_world_root rotation
    joint_rot: Tensor  # (T, 12, 4) w, x, y, z per JOINT_NAMES: child link relative to parent


@dataclass(frozen=True)
class HeadPose:
    """The head for the rig, per frame.

    ``T_world_head``: (T, 4, 4) frame at the head sphere centre with the ``neck`` link's axes:
    +x where the face looks, +y the top of the head, +z the head's right ear. ``centre``: (T, 3)
    (the translation of ``T_world_head``); ``radius``: the head sphere radius in metres.
    """

    T_world_head: Tensor
    centre: Tensor
    radius: float

    @property
    def forward(self) -> Tensor:
        """(T, 3) unit gaze direction (+x of the head frame)."""
        return self.T_world_head[..., :3, 0]

    @property
    def up(self) -> Tensor:
        """(T, 3) unit direction of the top of the head (+y of the head frame)."""
        return self.T_world_head[..., :3, 1]


class HumanoidFK:
    """Batched forward kinematics of one actor's humanoid.

    ``link_transforms(motion)`` -> (T, L, 4, 4) ``T_world_link`` for :data:`LINK_NAMES`;
    ``joints(motion)`` -> (T, 69, 3) FRAME-69 joints and their (69,) filled mask;
    ``head(motion)`` -> :class:`HeadPose`; ``lowest_point(motion)`` -> (T,) height of the
    lowest point of the body geometry.

    The transforms are composed directly from the clip's quaternions down the (fixed, 15-link)
    tree: ``T_child = T_parent @ [R(q) | origin]`` for spherical joints, the twist about +z of
    the stored quaternion for hinges, the identity for fixed joints; a few batched matrix
    products per link instead of an URDF chain. :attr:`chain` (built on first use) is the same
    body as a pytorch-kinematics chain of the converted URDF (:func:`humanoid_urdf`): the
    reference this FK is tested against.
    """

    def __init__(
        self,
        actor: Actor | None = None,
        *,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> None:
        self.actor = actor or Actor()
        self.model = humanoid_model(self.actor)
        self.dtype = dtype
        self.device = torch.device(device)
        self._chain: Any = None
        self._perm: Tensor | None = None
        self._prims = _primitive_tensors(self.model, dtype, self.device)
        # the tree in LINK_NAMES order: parent link index, joint origin, clip joint index
        spec = {j.child: j for j in self.model.joints}
        self._tree: list[tuple[int, int, str]] = []  # (parent link, clip joint or -1, kind)
        origins = []
        for name in LINK_NAMES[1:]:
            j = spec[name]
            kind = j.kind if j.kind != "revolute" else "hinge"
            clip_j = JOINT_NAMES.index(j.name) if j.name in JOINT_NAMES else -1
            self._tree.append((LINK_NAMES.index(j.parent), clip_j, kind))
            origins.append(j.origin)
        self._origins = torch.tensor(origins, dtype=dtype, device=self.device)  # (L - 1, 3)

    @property
    def chain(self) -> Any:
        """The pytorch-kinematics chain of :func:`humanoid_urdf` (built on first use)."""
        if self._chain is None:
            pk = _require("pytorch_kinematics")
            self._chain = pk.build_chain_from_urdf(humanoid_urdf(self.model)).to(
                dtype=self.dtype, device=self.device
            )
            names = self._chain.get_joint_parameter_names()
            # column of the FK input for each (clip joint, euler axis) pair
            cols: list[int] = []
            for j in JOINT_NAMES:
                if j in SPHERICAL_JOINTS:
                    cols.extend(names.index(f"{j}_{a}") for a in "xyz")
                else:
                    cols.append(names.index(j))
            if len(cols) != len(names) or sorted(cols) != list(range(len(names))):
                raise RuntimeError("humanoid URDF conversion lost a joint")  # pragma: no cover
            self._perm = torch.tensor(np.argsort(cols), device=self.device)
        return self._chain

    # -- angles -----------------------------------------------------------------------------

    def joint_angles(self, motion: PoseSequence) -> Tensor:
        """(T, D) pytorch-kinematics joint values (:attr:`chain` order) from the quaternions."""
        self.chain  # noqa: B018 - builds the chain and the column permutation
        assert self._perm is not None
        q = motion.joint_rot.to(device=self.device)
        parts = []
        for i, j in enumerate(JOINT_NAMES):
            if j in SPHERICAL_JOINTS:
                parts.append(quat_to_euler_xyz(q[:, i]))
            else:
                parts.append(_hinge_angle(q[:, i])[:, None])
        flat = torch.cat(parts, dim=-1)  # clip order
        return flat[:, self._perm].to(self.dtype)

    # -- transforms ---------------------------------------------------------------------------

    def link_transforms(self, motion: PoseSequence) -> Tensor:
        """(T, L, 4, 4) ``T_world_link`` of :data:`LINK_NAMES` (link frames, not mass centres)."""
        root_pos = motion.root_pos.to(device=self.device, dtype=self.dtype)
        if root_pos.ndim != 2 or root_pos.shape[-1] != 3:
            raise ValueError(f"motion.root_pos: expected shape (T, 3), got {tuple(root_pos.shape)}")
        n = root_pos.shape[0]
        q = motion.joint_rot.to(device=self.device, dtype=self.dtype)
        # hinges: the twist about +z of the stored quaternion (what the URDF's revolute joint
        # about +z turns by); spherical joints: the whole rotation
        hinge = [i for i, j in enumerate(JOINT_NAMES) if j in HINGE_JOINTS]
        q = q.clone()
        q[:, hinge, 1:3] = 0.0
        R_joint = _quat_to_matrix(q)  # (T, 12, 3, 3), normalised there
        R = [_quat_to_matrix(motion.root_rot.to(device=self.device, dtype=self.dtype))]
        p = [root_pos]
        for k, (parent, clip_j, kind) in enumerate(self._tree):
            Rp, pp = R[parent], p[parent]
            p.append(pp + (Rp @ self._origins[k][:, None])[..., 0])
            R.append(Rp if kind == "fixed" else Rp @ R_joint[:, clip_j])
        out = torch.zeros(n, len(LINK_NAMES), 4, 4, dtype=self.dtype, device=self.device)
        out[:, :, :3, :3] = torch.stack(R, dim=1)
        out[:, :, :3, 3] = torch.stack(p, dim=1)
        out[:, :, 3, 3] = 1.0
        return out

    def link_transforms_chain(self, motion: PoseSequence) -> Tensor:
        """:meth:`link_transforms` through the pytorch-kinematics :attr:`chain` (the reference:
        Euler angles of the quaternions into the converted URDF)."""
        root_pos = motion.root_pos.to(device=self.device, dtype=self.dtype)
        th = self.joint_angles(motion)
        T_base_link = self.chain.forward_kinematics_tensor(th)[
            self.chain.get_frame_indices(*LINK_NAMES)
        ].transpose(0, 1)  # (T, L, 4, 4)
        T_world_base = torch.zeros(root_pos.shape[0], 4, 4, dtype=self.dtype, device=self.device)
        T_world_base[:, :3, :3] = _quat_to_matrix(
            motion.root_rot.to(device=self.device, dtype=self.dtype)
        )
        T_world_base[:, :3, 3] = root_pos
        T_world_base[:, 3, 3] = 1.0
        return T_world_base[:, None] @ T_base_link

    def link_points(
        self, T_world_link: Tensor, link: str, offset: Tensor | tuple[float, float, float]
    ) -> Tensor:
        """(T, 3) world position of a point fixed in ``link`` at ``offset`` (metres, link frame)."""
        i = LINK_NAMES.index(link)
        off = torch.as_tensor(offset, dtype=T_world_link.dtype, device=T_world_link.device)
        return (T_world_link[:, i, :3, :3] @ off[:, None])[..., 0] + T_world_link[:, i, :3, 3]

    def joints(
        self, motion: PoseSequence, T_world_link: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """FRAME-69 joints: (T, 69, 3) world positions and a (69,) bool mask of filled joints.

        Joints the humanoid has no equivalent for (fingers) sit at their hand with mask False.
        """
        from egogeom.synth.joints import frame69_joints

        if T_world_link is None:
            T_world_link = self.link_transforms(motion)
        return frame69_joints(T_world_link, self.model)

    def head(self, motion: PoseSequence, T_world_link: Tensor | None = None) -> HeadPose:
        """Head sphere centre/radius and ``T_world_head`` (axes of the ``neck`` link) per frame."""
        if T_world_link is None:
            T_world_link = self.link_transforms(motion)
        T_neck = T_world_link[:, LINK_NAMES.index("neck")]
        c = torch.tensor(self.model.head_centre, dtype=T_neck.dtype, device=T_neck.device)
        T = T_neck.clone()
        T[:, :3, 3] = (T_neck[:, :3, :3] @ c[:, None])[..., 0] + T_neck[:, :3, 3]
        return HeadPose(T_world_head=T, centre=T[:, :3, 3], radius=self.model.head_radius)

    def lowest_point(self, T_world_link: Tensor, up: int = 1) -> Tensor:
        """(T,) smallest height (world axis ``up``) of any collision primitive, exactly."""
        return _lowest_point(T_world_link, self._prims, up)

    def foot_heights(self, T_world_link: Tensor, up: int = 1) -> Tensor:
        """(T, 2) lowest height of the right and left foot boxes."""
        low = _primitive_lowest(T_world_link, self._prims, up)
        idx = [self._prims["names"].index(n) for n in ("right_ankle", "left_ankle")]
        return low[:, idx]

    def legs_ik(
        self,
        motion: PoseSequence,
        targets: Tensor,
        foot_rotation: Tensor | None = None,
        *,
        T_world_link: Tensor | None = None,
        softness: float = 0.002,
        bend: float | Tensor | None = -1.0,
    ) -> tuple[Tensor, Tensor]:
        """Two-bone IK of both legs: joint rotations that put each ankle on its target.

        targets: (T, 2, 3) world ankle positions, right then left leg; foot_rotation: optional
        (T, 2, 3, 3) world rotations wanted for the ankle links (default: kept as they are).
        Each hip (spherical) and knee (hinge about +z) comes from :func:`two_bone_ik` with the
        knee's swivel plane kept closest to the current one and the knee angle's sign ``bend``
        (default -1: knees bend forward; a (T, 2) tensor per frame and leg; None: the sign of
        the current knee angle, which flips the knee where a clip hyperextends it);
        each ankle then turns so that its foot gets ``foot_rotation``. Bone lengths are the
        model's (FK consumes only rotations), root and all other joints are unchanged.
        Returns ``joint_rot`` (T, 12, 4) and ``reached`` (T, 2) bool (False where the target
        was in the soft last ``softness`` of the reach or beyond, see :func:`two_bone_ik`: the
        leg then stretches toward it, short by millimetres within reach).
        """
        if T_world_link is None:
            T_world_link = self.link_transforms(motion)
        f64 = torch.float64
        T = T_world_link.to(f64)
        tg = torch.as_tensor(targets).to(device=T.device, dtype=f64)
        if tg.shape != (T.shape[0], 2, 3):
            raise ValueError(f"targets: expected shape ({T.shape[0]}, 2, 3), got {tuple(tg.shape)}")
        jr = motion.joint_rot.to(device=T.device)
        out = jr.clone()
        R_root = T[:, LINK_NAMES.index("root"), :3, :3]
        reached = []
        for k, side in enumerate(("right", "left")):
            hip_l, ank_l = LINK_NAMES.index(f"{side}_hip"), LINK_NAMES.index(f"{side}_ankle")
            ji = [JOINT_NAMES.index(f"{side}_{j}") for j in ("hip", "knee", "ankle")]
            L1 = float(np.linalg.norm(self.model.joint(f"{side}_knee").origin))
            L2 = float(np.linalg.norm(self.model.joint(f"{side}_ankle").origin))
            if bend is None:
                sign = torch.where(_hinge_angle(jr[:, ji[1]].to(f64)) > 0, 1.0, -1.0).to(f64)
            else:
                sign = torch.as_tensor(bend, dtype=f64, device=T.device)
                sign = sign[:, k] if sign.ndim == 2 else sign
            R_hip, theta, ok = two_bone_ik(
                T[:, hip_l, :3, 3], T[:, hip_l, :3, 2], tg[:, k], L1, L2, sign, softness
            )
            R_foot = T[:, ank_l, :3, :3] if foot_rotation is None else foot_rotation[:, k].to(f64)
            half = 0.5 * theta
            zero = torch.zeros_like(theta)
            q_knee = torch.stack([torch.cos(half), zero, zero, torch.sin(half)], -1)
            R_knee = R_hip @ _quat_to_matrix(q_knee)
            new = torch.stack(
                [
                    _matrix_to_quat(R_root.transpose(-1, -2) @ R_hip),
                    q_knee,
                    _matrix_to_quat(R_knee.transpose(-1, -2) @ R_foot),
                ],
                dim=1,
            ).to(jr.dtype)
            old = jr[:, ji]
            # stay in the hemisphere of the old quaternions (blending and slerp need it)
            new = torch.where((new * old).sum(-1, keepdim=True) < 0, -new, new)
            out[:, ji] = new
            reached.append(ok)
        return out, torch.stack(reached, dim=-1)


def _primitive_tensors(
    model: HumanoidModel, dtype: torch.dtype, device: torch.device
) -> dict[str, Any]:
    prims = model.all_primitives
    return {
        "names": [p.name for p in prims],
        "link_index": torch.tensor([LINK_NAMES.index(p.link) for p in prims], device=device),
        "kind": [p.kind for p in prims],
        "centre": torch.tensor([p.centre for p in prims], dtype=dtype, device=device),
        "rotation": torch.tensor([p.rotation for p in prims], dtype=dtype, device=device),
        "radius": torch.tensor([p.radius for p in prims], dtype=dtype, device=device),
        "half_length": torch.tensor([p.half_length for p in prims], dtype=dtype, device=device),
        "half_extents": torch.tensor([p.half_extents for p in prims], dtype=dtype, device=device),
    }


def _primitive_lowest(T_world_link: Tensor, prims: dict[str, Any], up: int) -> Tensor:
    """(T, P) lowest height of each primitive: sphere c - r, capsule min end - r, box min corner."""
    T = T_world_link[:, prims["link_index"]]  # (T, P, 4, 4)
    R = T[..., :3, :3] @ prims["rotation"].to(T.dtype)  # primitive axes in world
    c = (T[..., :3, :3] @ prims["centre"].to(T.dtype)[..., None])[..., 0] + T[..., :3, 3]
    cu = c[..., up]
    # support of the shape in direction -up: |R^T e_up| weighted by half sizes
    ru = R[..., up, :].abs()  # (T, P, 3): |cos| between each primitive axis and up
    box = (ru * prims["half_extents"].to(T.dtype)).sum(-1)
    cap = ru[..., 2] * prims["half_length"].to(T.dtype) + prims["radius"].to(T.dtype)
    return cu - torch.where(
        prims["half_length"].to(T.dtype) > 0,
        cap,
        torch.where(prims["radius"] > 0, prims["radius"].to(T.dtype), box),
    )


def _lowest_point(T_world_link: Tensor, prims: dict[str, Any], up: int) -> Tensor:
    return _primitive_lowest(T_world_link, prims, up).min(dim=-1).values
