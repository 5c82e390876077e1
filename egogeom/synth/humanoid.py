"""The DeepMimic humanoid of ``pybullet_data``: its links and driven joints, and the body of
one actor (:func:`humanoid_model`: the shipped URDF scaled by 0.25 x actor scale x per-segment
proportions, plus filler capsules that close the physics body's gaps).

Body frame axes (every link, at rest, and the world of the clips): **+x forward** (the face and
the toes point along +x), **+y up**, **+z to the body's right** (right hip at +z). Knees bend by a
negative angle about +z, elbows by a positive one. Posing the body is
:class:`~egogeom.synth.kinematics.HumanoidFK`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

from egogeom.synth.actor import Actor
from egogeom.synth.urdf import URDF_SCALE, JointSpec, Primitive, kinematic_urdf, parse_urdf

__all__ = [
    "LINK_NAMES",
    "JOINT_NAMES",
    "SPHERICAL_JOINTS",
    "HINGE_JOINTS",
    "HumanoidModel",
    "humanoid_model",
    "humanoid_urdf",
]

#: Links whose world transforms
#: :meth:`~egogeom.synth.kinematics.HumanoidFK.link_transforms` returns, in this order.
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


@dataclass(frozen=True)
class HumanoidModel:
    """The humanoid of one actor: joint offsets (parent link frame) and collision primitives."""

    joints: tuple[JointSpec, ...]
    primitives: tuple[Primitive, ...]
    actor: Actor = field(default_factory=Actor)
    fillers: tuple[Primitive, ...] = ()

    @property
    def all_primitives(self) -> tuple[Primitive, ...]:
        """Collision primitives followed by the fillers (the visible body)."""
        return self.primitives + self.fillers

    def joint(self, name: str) -> JointSpec:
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
    joints, prims = parse_urdf()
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
        out_joints.append(JointSpec(j.name, kind, j.parent, j.child, (x, y, z), j.axis))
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
    """The kinematic-only URDF (:func:`~egogeom.synth.urdf.kinematic_urdf`) of ``model`` (or of
    the humanoid of an actor, default the shipped body)."""
    if not isinstance(model, HumanoidModel):
        model = humanoid_model(model)
    return kinematic_urdf(model.joints)
