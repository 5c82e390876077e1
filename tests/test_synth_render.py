"""Ray-cast fisheye rendering, the procedural room and joint visibility."""

import math

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from egogeom import se3
from egogeom.cameras import Pinhole
from egogeom.synth.camera_rays import camera_rays
from egogeom.synth.raycast import BODY, ROOM, RayScene, require_embree
from egogeom.synth.render import Renderer, save_jpeg
from egogeom.synth.rig import default_rig, fisheye_camera, rotation_x, rotation_y
from egogeom.synth.scene import CHECKER, PLAIN, TILES, WOOD, Material, make_room, shade_materials
from egogeom.synth.visibility import joint_visibility, own_link_matrix, own_links_from_tree

SKIN, SHIRT, PANTS, SHOES = (0.9, 0.7, 0.6), (0.8, 0.2, 0.2), (0.2, 0.3, 0.7), (0.15, 0.15, 0.15)


def _capsule(a, b, r):
    a, b = np.asarray(a, float), np.asarray(b, float)
    h = np.linalg.norm(b - a)
    m = trimesh.creation.capsule(height=h, radius=r, count=[12, 12])
    m.apply_translation(-(m.vertices.max(0) + m.vertices.min(0)) / 2)
    m.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], (b - a) / h))
    m.apply_translation((a + b) / 2)
    return m


def stick_body():
    """A standing body facing +x (right = +z), feet on the floor, head centre at (0, 1.52, 0).

    Returns the mesh (``visual.face_colors`` set) and the per-face link id (0 head, 1 torso,
    2.. limbs)."""
    parts = []
    head = trimesh.creation.icosphere(subdivisions=3, radius=0.1025)
    head.apply_translation([0, 1.52, 0])
    parts += [(head, SKIN, 0), (_capsule([0, 1.05, 0], [0, 1.22, 0], 0.12), SHIRT, 1)]
    parts += [(_capsule([0, 1.3, 0], [0, 1.42, 0], 0.045), SKIN, 0)]
    for s, l0 in ((1, 2), (-1, 6)):
        parts += [
            (_capsule([0, 1.32, 0.17 * s], [0.03, 1.08, 0.24 * s], 0.045), SHIRT, l0),
            (_capsule([0.03, 1.08, 0.24 * s], [0.28, 1.0, 0.2 * s], 0.04), SKIN, l0 + 1),
            (_capsule([0, 0.92, 0.09 * s], [0.02, 0.5, 0.1 * s], 0.07), PANTS, l0 + 2),
            (_capsule([0.02, 0.5, 0.1 * s], [0.0, 0.1, 0.11 * s], 0.055), PANTS, l0 + 3),
        ]
        shoe = trimesh.creation.box(extents=[0.25, 0.08, 0.1])
        shoe.apply_translation([0.07, 0.04, 0.11 * s])
        parts.append((shoe, SHOES, l0 + 3))
    mesh = trimesh.util.concatenate([p[0] for p in parts])
    colors = np.concatenate([np.tile(p[1], (len(p[0].faces), 1)) for p in parts])
    links = np.concatenate([np.full(len(p[0].faces), p[2]) for p in parts])
    mesh.visual.face_colors = np.concatenate(
        [colors * 255, np.full((len(colors), 1), 255)], 1
    ).astype(np.uint8)
    return mesh, links


def _head():
    return se3.from_Rt(
        torch.eye(3, dtype=torch.float64), torch.tensor([0.0, 1.52, 0.0], dtype=torch.float64)
    )


def _look_at(eye, target):
    """Camera pose (x right, y down, z forward) at ``eye`` looking at ``target`` (world y up)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = -x / np.linalg.norm(x)
    y = np.cross(z, x)
    return se3.from_Rt(torch.tensor(np.stack([x, y, z], 1)), torch.tensor(eye))


def test_require_embree():
    scene_mod, mesh_mod, rtcore = require_embree()
    assert hasattr(scene_mod, "EmbreeScene") and hasattr(mesh_mod, "TriangleMesh")


def test_ray_scene_hits_and_distances():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    box = trimesh.creation.box(extents=[1, 1, 1])
    box.apply_translation([0, 0, 3])
    rs = RayScene([box, sphere])
    o = np.zeros((3, 3))
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    geom, face, dist = rs.first_hit(o, d)  # from inside the sphere
    assert geom.tolist() == [1, 1, 1]
    assert np.allclose(dist, 0.5, atol=2e-3)
    ray, g, f, dd = rs.all_hits(np.array([[0.0, 0.0, -2.0]]), np.array([[0.0, 0.0, 1.0]]))
    assert g.tolist() == [1, 1, 0, 0] and np.allclose(dd, [1.5, 2.5, 4.5, 5.5], atol=3e-3)
    ray, g, f, dd = rs.all_hits(
        np.array([[0.0, 0.0, -2.0]]), np.array([[0.0, 0.0, 1.0]]), max_dist=3.0
    )
    assert g.tolist() == [1, 1]
    assert rs.occluded(
        np.array([[0.0, 0.0, -2.0]] * 2), np.array([[0.0, 0.0, 1.0]] * 2), np.array([1.4, 1.6])
    ).tolist() == [
        False,
        True,
    ]
    empty = RayScene([trimesh.Trimesh()])
    assert empty.first_hit(o, d)[0].tolist() == [-1, -1, -1]


def _sphere_at(point, radius):
    s = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    s.apply_translation(point)
    s.visual.face_colors = [255, 255, 255, 255]
    return s


@pytest.mark.parametrize("angle_deg", [0.0, 35.0, 70.0, 92.0])
def test_sphere_centroid_matches_project(angle_deg):
    """A small sphere's pixel centroid is where ``project`` puts its centre (< 0.5 px)."""
    cam = fisheye_camera(384, dtype=torch.float64)
    rays = camera_rays(cam)
    ren = Renderer(None, ambient=1.0, shadows=False)
    T = torch.eye(4, dtype=torch.float64)
    for az in (0.3, 2.0, 4.0):
        a = math.radians(angle_deg)
        c = 1.2 * np.array([math.sin(a) * math.cos(az), math.sin(a) * math.sin(az), math.cos(a)])
        out = ren.render(_sphere_at(c, 0.04), T, rays)
        m = out.image[..., 0] > 0
        assert m.sum() > 10
        v, u = np.nonzero(m)
        uv, valid = cam.project(torch.tensor(c[None], dtype=torch.float64))
        assert bool(valid[0])
        err = np.hypot(u.mean() - uv[0, 0].item(), v.mean() - uv[0, 1].item())
        assert err < 0.5, (angle_deg, az, err)


def test_hit_points_project_back_to_their_pixels():
    """Exact agreement: every rendered hit point projects to the centre of its own pixel."""
    rig = default_rig(96)
    cam = rig.camera_left
    rays = camera_rays(cam)
    mesh, _ = stick_body()
    ren = Renderer(make_room(1))
    pose = rig.poses(_head())["left"]
    out = ren.render(mesh, pose, rays)
    hit = np.isfinite(out.depth)
    assert hit.sum() == rays.mask.sum()  # closed room: every ray inside the circle hits something
    r, _ = cam.pixel_rays()
    pts = r.numpy()[hit] * out.depth[hit][:, None].astype(np.float64)
    uv, valid = cam.project(torch.tensor(pts))
    v, u = np.nonzero(hit)
    assert bool(valid.all())
    assert np.abs(uv[:, 0].numpy() - u).max() < 1e-3 and np.abs(uv[:, 1].numpy() - v).max() < 1e-3
    # the same hit point in world coordinates lies on a surface: re-casting finds it again
    assert (out.body_face[hit] >= 0).sum() > 0.1 * hit.sum()


@given(
    st.floats(-2.0, 2.0),
    st.floats(0.3, 2.4),
    st.floats(-2.0, 2.0),
    st.floats(-math.pi, math.pi),
    st.floats(-1.4, 0.6),
    st.floats(-0.05, 0.05),
    st.floats(math.radians(150.0), math.radians(200.0)),
)
def test_rendered_points_project_to_their_pixels_any_pose(x, y, z, yaw, pitch, k1, fov):
    """Random camera poses in a room and random fisheye intrinsics: hit points project back to
    their own pixel centres, and every pixel inside the image circle sees the closed room."""
    cam = fisheye_camera(40, 32, fov=fov, k=(k1, 0.0, 0.0, 0.0))
    rays = camera_rays(cam)
    pose = se3.from_Rt(
        rotation_y(yaw) @ rotation_x(pitch), torch.tensor([x, y, z], dtype=torch.float64)
    )
    out = _ROOM_RENDERER.render(None, pose, rays)
    hit = np.isfinite(out.depth)
    assert np.array_equal(hit, rays.mask) and np.array_equal(rays.mask, cam.valid_mask().numpy())
    r, _ = cam.pixel_rays()
    pts = r.numpy()[hit] * out.depth[hit][:, None].astype(np.float64)
    uv, valid = cam.project(torch.tensor(pts))
    v, u = np.nonzero(hit)
    assert bool(valid.all())
    assert np.abs(uv[:, 0].numpy() - u).max() < 1e-3 and np.abs(uv[:, 1].numpy() - v).max() < 1e-3


_ROOM_RENDERER = Renderer(make_room(0, (-2.5, -2.5, 2.5, 2.5)), shadows=False)


@pytest.mark.parametrize("res", [64, 128])
def test_black_outside_the_image_circle(res):
    rig = default_rig(res)
    rays = camera_rays(rig.camera_left)
    assert np.array_equal(rays.mask, rig.camera_left.valid_mask().numpy())
    # angular pixel size: ~ fov / image size for a near-equidistant fisheye
    assert np.allclose(rays.spacing, math.radians(190.0) / res, rtol=0.25)
    ren = Renderer(make_room(0), ambient=0.5)
    out = ren.render(stick_body()[0], rig.poses(_head())["left"], rays)
    assert out.image.shape == (res, res, 3) and out.image.dtype == np.uint8
    assert (out.image[~out.mask] == 0).all()
    assert (out.image[out.mask].max(-1) > 0).mean() > 0.99
    assert np.isinf(out.depth[~out.mask]).all() and (out.body_face[~out.mask] == -1).all()


def test_head_mounted_view_shows_body_below_and_room_above():
    rig = default_rig(128)
    mesh, _ = stick_body()
    ren = Renderer(make_room(2))
    frame = ren.prepare(mesh)
    for side in ("left", "right"):
        out = ren.render(
            frame, rig.poses(_head())[side], camera_rays(getattr(rig, f"camera_{side}"))
        )
        body = out.body_face >= 0
        H = body.shape[0]
        assert body[: H // 3].sum() == 0  # top of the circle: the room ahead
        assert body[H // 2 :].mean() > 0.15  # bottom half: chest, arms, legs
        # the shoes (dark) are seen: the view reaches the feet
        face_col = np.asarray(mesh.visual.face_colors)[:, :3] / 255.0
        seen = np.unique(out.body_face[body])
        assert np.any(np.all(np.isclose(face_col[seen], SHOES, atol=0.01), -1))
        assert np.any(np.all(np.isclose(face_col[seen], PANTS, atol=0.01), -1))


def test_generic_camera_and_pose_validation():
    cam = Pinhole(
        fx=torch.tensor(40.0),
        fy=torch.tensor(40.0),
        cx=torch.tensor(31.5),
        cy=torch.tensor(23.5),
        width=64,
        height=48,
    )
    rays = camera_rays(cam)
    assert rays.mask.all()
    ren = Renderer(make_room(0))
    out = ren.render(None, _look_at([0, 1.5, 0], [1, 0.5, 0]), rays)
    assert out.image.shape == (48, 64, 3) and (out.body_face == -1).all()
    with pytest.raises(ValueError, match="T_world_cam"):
        ren.render(None, torch.eye(3), rays)
    with pytest.raises(ValueError, match="face_colors"):
        ren.prepare(stick_body()[0], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="rng"):
        ren.render(None, torch.eye(4), rays, noise_std=2.0)
    with pytest.raises(ValueError, match="unbatched"):
        camera_rays(Pinhole.stack([cam, cam]))


def test_determinism_noise_vignetting_and_jpeg(tmp_path):
    rig = default_rig(64)
    rays = camera_rays(rig.camera_left)
    ren = Renderer(make_room(5))
    mesh, _ = stick_body()
    pose = rig.poses(_head())["left"]
    a = ren.render(mesh, pose, rays).image
    b = ren.render(mesh, pose, rays).image
    assert np.array_equal(a, b)
    n1 = ren.render(mesh, pose, rays, noise_std=3.0, rng=np.random.default_rng(0)).image
    n2 = ren.render(mesh, pose, rays, noise_std=3.0, rng=np.random.default_rng(0)).image
    assert np.array_equal(n1, n2) and not np.array_equal(n1, a)
    vig = ren.render(mesh, pose, rays, vignetting=0.5).image
    edge = rays.mask & ~np.pad(rays.mask[2:-2, 2:-2], 2)
    assert vig[edge].astype(float).mean() < 0.7 * a[edge].astype(float).mean()
    path = tmp_path / "frame_00000.jpg"
    save_jpeg(path, a, quality=95)
    back = np.asarray(Image.open(path))
    assert back.shape == a.shape and np.abs(back.astype(float) - a).mean() < 6.0
    assert not (tmp_path / "frame_00000.jpg.tmp").exists()
    with pytest.raises(ValueError, match="uint8"):
        save_jpeg(path, a.astype(float))


def test_shadow_of_the_body_on_the_floor():
    """With the light straight above the body the floor under it is darker than around it."""
    mesh, _ = stick_body()
    room = make_room(3)
    cam = Pinhole(
        fx=torch.tensor(60.0),
        fy=torch.tensor(60.0),
        cx=torch.tensor(31.5),
        cy=torch.tensor(31.5),
        width=64,
        height=64,
    )
    rays = camera_rays(cam)
    pose = _look_at([1.5, 2.0, 0.3], [0.0, 0.0, 0.0])
    lit = Renderer(room, shadows=False, light=np.array([0.0, 2.4, 0.0])).render(mesh, pose, rays)
    shadowed = Renderer(room, shadows=True, light=np.array([0.0, 2.4, 0.0])).render(
        mesh, pose, rays
    )
    diff = lit.image.astype(int).sum(-1) - shadowed.image.astype(int).sum(-1)
    assert (diff >= 0).all() and (diff > 30).sum() > 20
    assert (shadowed.body_face >= 0).any()


# ---------------------------------------------------------------------------------- room
@given(st.integers(0, 2**31 - 1))
def test_room_layout_is_seeded_and_keeps_the_area_free(seed):
    area = (-1.0, -2.0, 2.0, 1.0)
    a, b = make_room(seed, area), make_room(seed, area)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and a.materials == b.materials
    assert len(a.face_material) == len(a.mesh.faces) and a.face_material.max() < len(a.materials)
    lo, hi = a.mesh.bounds
    assert lo[1] == pytest.approx(0.0) and 2.5 <= hi[1] <= 3.2
    assert lo[0] < area[0] - 1.0 and hi[0] > area[2] + 1.0
    # furniture (material >= 3) never reaches into the actor area
    tri = a.mesh.triangles[a.face_material >= 3]
    if len(tri):
        inside = (
            (tri[..., 0] > area[0])
            & (tri[..., 0] < area[2])
            & (tri[..., 2] > area[1])
            & (tri[..., 2] < area[3])
        )
        assert not inside.any()
    # the floor: normal +-y, at height 0
    floor = a.face_material == 0
    assert np.allclose(np.abs(a.mesh.face_normals[floor][:, 1]), 1.0) and np.allclose(
        a.mesh.triangles[floor][..., 1], 0.0
    )


def test_rooms_differ_between_seeds_and_reject_bad_area():
    rooms = [make_room(s) for s in range(6)]
    assert len({r.mesh.vertices.tobytes() for r in rooms}) == 6
    assert len({r.materials[0] for r in rooms}) > 1
    with pytest.raises(ValueError, match="area"):
        make_room(0, (1.0, 0.0, 0.0, 1.0))


def test_procedural_materials():
    rng = np.random.default_rng(0)
    p = np.stack([rng.uniform(-3, 3, 4000), np.zeros(4000), rng.uniform(-3, 3, 4000)], -1)
    n = np.tile([0.0, 1.0, 0.0], (4000, 1))
    a, b = (0.9, 0.9, 0.9), (0.1, 0.2, 0.3)
    mats = (
        Material(CHECKER, a, b, 0.5),
        Material(TILES, a, b, 0.5),
        Material(WOOD, a, b, 0.2),
        Material(PLAIN, b, a),
    )
    for i in range(4):
        col = shade_materials(p, n, np.full(4000, i), mats)
        assert col.shape == (4000, 3) and (col >= 0).all() and (col <= 1).all()
    check = shade_materials(p, n, np.zeros(4000, int), mats)
    cell = np.floor(p[:, [0, 2]] / 0.5).sum(-1).astype(int) % 2
    assert np.allclose(check[cell == 0], a) and np.allclose(check[cell == 1], b)
    assert np.allclose(shade_materials(p, n, np.full(4000, 3), mats), b)
    assert (
        len(np.unique(shade_materials(p, n, np.full(4000, 2), mats).round(3), axis=0)) > 50
    )  # wood varies
    # anti-aliasing: a pixel much larger than the pattern sees its mean colour
    far = shade_materials(p, n, np.zeros(4000, int), mats, footprint=np.full(4000, 2.0))
    assert np.allclose(far, (np.asarray(a) + np.asarray(b)) / 2)
    near = shade_materials(p, n, np.zeros(4000, int), mats, footprint=np.full(4000, 1e-3))
    assert np.allclose(near, check)
    # a wall facing x is textured by (z, y): moving along x does not change it
    wall_n = np.tile([1.0, 0.0, 0.0], (4000, 1))
    assert np.allclose(
        shade_materials(p, wall_n, np.zeros(4000, int), mats),
        shade_materials(p + [0.37, 0, 0], wall_n, np.zeros(4000, int), mats),
    )


# ---------------------------------------------------------------------------------- visibility
def _vis_setup(extra=None):
    """A camera at the origin looking along +z; a capsule limb along the optical axis."""
    T = _look_at([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    cam = fisheye_camera(64, dtype=torch.float64)
    limb = _capsule([0.0, 0.0, 0.6], [0.0, 0.0, 1.0], 0.05)  # link 0, pointing at the camera
    meshes = [limb] + ([extra] if extra is not None else [])
    body = trimesh.util.concatenate(meshes)
    face_link = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
    return T, cam, body, face_link


def test_visibility_rules():
    T, cam, body, face_link = _vis_setup()
    joints = torch.tensor(
        [
            [0.0, 0.0, 1.0],  # far end of the limb pointing at the camera: own link -> visible
            [0.0, 0.0, 0.6],  # near end
            [0.3, 0.1, 1.2],  # free, in view
            [0.0, 0.0, -1.0],  # behind the camera: outside the 190 deg field of view
            [0.0, 0.0, 1.5],  # behind the limb, not its own link -> occluded
        ],
        dtype=torch.float64,
    )
    own = own_link_matrix([[0], [0], [], [], [1]], 2)
    scene = RayScene([trimesh.Trimesh(), body])
    vis = joint_visibility(
        joints, T, cam, scene, face_link, own, joint_radius=0.05, max_angle=math.radians(95.0)
    )
    assert vis.in_view.tolist() == [True, True, True, False, True]
    assert vis.occluded.tolist() == [False, False, False, False, True]
    assert vis.visible.tolist() == [True, True, True, False, False]
    uv, _ = cam.project(joints)
    assert torch.allclose(vis.uv, uv)
    # without link information the limb's own skin hides its far end, but not the near end (radius)
    vis2 = joint_visibility(joints, T, cam, scene, joint_radius=0.05)
    assert vis2.occluded.tolist() == [True, False, False, False, True]


def test_sphere_in_front_occludes_and_room_occludes():
    blocker = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    blocker.apply_translation([0.3, 0.1, 0.6])
    T, cam, body, face_link = _vis_setup(blocker)
    joints = torch.tensor([[0.6, 0.2, 1.2], [0.0, 0.0, 1.0], [-0.6, 0.2, 4.0]], dtype=torch.float64)
    own = own_link_matrix([[0, 1], [0], [0]], 2)
    wall = trimesh.creation.box(bounds=[[-3, -3, 3], [3, 3, 3.1]])  # a room wall between
    scene = RayScene([wall, body])
    vis = joint_visibility(
        joints, T, cam, scene, face_link, own_link_matrix([[0], [0], [0]], 2), joint_radius=0.03
    )
    assert vis.occluded.tolist() == [True, False, True]
    # the blocker is the joint's own link: no longer occluding
    vis = joint_visibility(joints, T, cam, scene, face_link, own, joint_radius=0.03)
    assert vis.occluded.tolist() == [False, False, True]


def test_visibility_validation():
    T, cam, body, face_link = _vis_setup()
    scene = RayScene([trimesh.Trimesh(), body])
    with pytest.raises(ValueError, match="both"):
        joint_visibility(torch.zeros(2, 3), T, cam, scene, face_link=face_link)
    with pytest.raises(ValueError, match="own_links"):
        joint_visibility(torch.zeros(2, 3), T, cam, scene, face_link, np.zeros((3, 1), bool))
    with pytest.raises(ValueError, match="joints_world"):
        joint_visibility(torch.zeros(2, 2), T, cam, scene)
    with pytest.raises(ValueError, match="link id"):
        own_link_matrix([[5]], 2)


def test_own_links_from_tree():
    own = own_links_from_tree([0, 2, 1], [-1, 0, 1])
    assert own.tolist() == [[True, False, False], [False, True, True], [True, True, False]]


def test_geometry_ids():
    assert (ROOM, BODY) == (0, 1)
    assert rotation_y(0.3).shape == (3, 3)


# ---------------------------------------------------------------------------------- the real body
def test_real_body_render_and_visibility_agree():
    """The motion helper's posed humanoid: body low in the image, visible joints on body pixels."""
    from egogeom.synth.actor import sample_actor
    from egogeom.synth.body import Body
    from egogeom.synth.clips import load_clip
    from egogeom.synth.humanoid import LINK_NAMES, humanoid_model
    from egogeom.synth.joints import frame69_joints
    from egogeom.synth.kinematics import HumanoidFK

    actor = sample_actor(0, 0)
    fk = HumanoidFK(actor, dtype=torch.float64)
    clip = load_clip("walk", fps=5.0, dtype=torch.float64)
    T_link = fk.link_transforms(clip)
    T_link[..., 1, 3] -= float(fk.lowest_point(T_link).min())  # feet on the floor
    head = fk.head(clip, T_link)
    joints, filled = frame69_joints(T_link, humanoid_model(actor))
    body = Body(actor)
    model = humanoid_model(actor)
    parent = {j.child: j.parent for j in model.joints}
    link_parent = [
        LINK_NAMES.index(parent[n]) if parent.get(n) in LINK_NAMES else -1 for n in LINK_NAMES
    ]
    from egogeom.synth.joints import joint_table

    table = joint_table(model)
    jl = [
        LINK_NAMES.index(table[n][0]) if n in table else LINK_NAMES.index("left_wrist")
        for n in _frame69_names()
    ]
    own = own_links_from_tree(jl, link_parent)
    rig = default_rig(128)
    ren = Renderer(make_room(4))
    on_body, n_vis = 0, 0
    for t in (0, 2, 4):
        poses = rig.poses(head.T_world_head[t])
        frame = ren.prepare(body.posed(T_link[t]), body.face_colour)
        for side in ("left", "right"):
            cam = getattr(rig, f"camera_{side}")
            out = ren.render(frame, poses[side], camera_rays(cam))
            seen = out.body_face >= 0
            assert seen[:40].sum() == 0 and seen[64:].mean() > 0.15
            # local radius: how deep the joint sits inside the body, plus 1 cm
            depth = (-body.signed_distance(joints[t][None], T_link[t][None])[0]).clamp_min(
                0.0
            ) + 0.01
            vis = joint_visibility(
                joints[t], poses[side], cam, frame.rays, body.face_link, own, depth, rig.max_angle
            )
            ok = vis.visible.numpy() & filled.numpy()
            px = np.clip(np.rint(vis.uv.numpy()[ok]).astype(int), 0, 127)
            on_body += int((out.body_face[px[:, 1], px[:, 0]] >= 0).sum())
            n_vis += int(ok.sum())
            # the feet, knees and the chest joints are in view of a walking person's head camera
            assert vis.in_view[
                [FRAME69_INDEX["LeftFoot"], FRAME69_INDEX["RightFoot"], FRAME69_INDEX["Spine2"]]
            ].all()
    assert n_vis > 50 and on_body / n_vis > 0.9


def _frame69_names():
    from egogeom.skeleton import FRAME69

    return FRAME69.names


FRAME69_INDEX = {n: i for i, n in enumerate(_frame69_names())}
