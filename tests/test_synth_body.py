"""The posable, coloured body mesh and its exact inside/outside test."""

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import given
from hypothesis import strategies as st

from egogeom.synth.actor import PARTS, sample_actor
from egogeom.synth.body import Body, primitive_signed_distance
from egogeom.synth.clips import load_clip
from egogeom.synth.humanoid import LINK_NAMES
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.urdf import Primitive


@pytest.fixture(scope="module")
def setup():
    actor = sample_actor(np.random.default_rng(2), 2)
    fk = HumanoidFK(actor, dtype=torch.float64)
    clip = load_clip("cartwheel", dtype=torch.float64).slice(0, 50)
    return actor, fk, Body(actor), fk.link_transforms(clip)


def test_mesh_layout(setup):
    actor, _, body, _ = setup
    assert 4000 <= body.n_faces <= 8000
    F = body.n_faces
    assert (
        body.faces.shape == (F, 3)
        and body.face_link.shape == (F,)
        and body.face_colour.shape == (F, 3)
    )
    assert set(np.unique(body.face_link)) == set(range(len(LINK_NAMES)))
    # every face's vertices belong to the face's link
    assert (body.vertex_link[body.faces] == body.face_link[:, None]).all()
    palette = np.asarray(actor.palette)
    np.testing.assert_array_equal(body.face_colour, palette[body.face_part])
    # feet wear shoes, the head has hair and skin
    assert (
        body.face_part[body.face_link == LINK_NAMES.index("left_ankle")] == PARTS.index("shoes")
    ).all()
    head = body.face_part[body.face_link == LINK_NAMES.index("neck")]
    assert (head == PARTS.index("hair")).any() and (head == PARTS.index("skin")).any()
    assert body.face_colour_u8().dtype == np.uint8 and body.face_colour_u8().shape == (F, 4)


def test_posing_is_rigid_per_link_and_matches_batch(setup):
    _, _, body, T = setup
    batch = body.posed_vertices_batch(T)
    for t in (0, 17, 49):
        v = body.posed_vertices(T[t])
        np.testing.assert_allclose(v, batch[t].numpy(), atol=1e-12)
        for sl in body.link_slices:
            rest = body.vertices[sl]
            d0 = np.linalg.norm(rest[:, None] - rest[None, ::7], axis=-1)
            d1 = np.linalg.norm(v[sl][:, None] - v[sl][None, ::7], axis=-1)
            np.testing.assert_allclose(d0, d1, atol=1e-12)
    mesh = body.posed(T[5])
    assert isinstance(mesh, trimesh.Trimesh) and len(mesh.faces) == body.n_faces
    np.testing.assert_array_equal(mesh.faces, body.faces)  # process=False keeps face order


def test_mesh_is_inscribed_in_the_analytic_shapes(setup):
    _, _, body, T = setup
    v = body.posed_vertices_batch(T[::10])
    sd = body.signed_distance(v, T[::10])
    assert float(sd.max()) < 1e-9  # every vertex is on or inside a shape
    # faces' centroids are within the tessellation error of their own shape's surface
    from egogeom.synth.body import _tensors

    cent = v[:, body.faces].mean(dim=-2)
    per = primitive_signed_distance(cent, T[::10], _tensors(body.primitives, torch.float64, "cpu"))
    own = per.gather(
        -1, torch.from_numpy(body.face_primitive)[None, :, None].expand(per.shape[0], -1, 1)
    )[..., 0]
    assert float(own.max()) < 1e-9 and float(own.min()) > -0.01


@given(st.sampled_from(["sphere", "capsule", "box"]), st.integers(0, 2**31 - 1))
def test_signed_distance_matches_trimesh_per_primitive(kind, seed):
    rng = np.random.default_rng(seed)
    p = Primitive(
        "root",
        kind,
        (0.1, 0.2, -0.1),
        ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
        radius=0.1 if kind != "box" else 0.0,
        half_length=0.15 if kind == "capsule" else 0.0,
        half_extents=(0.1, 0.05, 0.2) if kind == "box" else (0.0, 0.0, 0.0),
    )
    from egogeom.synth.body import _primitive_mesh, _tensors

    v, f = _primitive_mesh(p, detail=3.0)
    mesh = trimesh.Trimesh(v, f, process=False)
    pts = rng.uniform(-0.5, 0.5, size=(64, 3))
    T = torch.eye(4, dtype=torch.float64).expand(len(LINK_NAMES), 4, 4)
    sd = primitive_signed_distance(torch.from_numpy(pts), T, _tensors((p,), torch.float64, "cpu"))[
        :, 0
    ].numpy()
    from scipy.spatial import cKDTree

    surface, _ = trimesh.sample.sample_surface(mesh, 40000, seed=0)
    dist = cKDTree(surface).query(pts)[0]
    ref = np.where(mesh.contains(pts), -dist, dist)  # ray-test sign, sampled distance
    far = np.abs(ref) > 0.01  # away from the tessellation error band
    assert (np.sign(sd[far]) == np.sign(ref[far])).all()
    np.testing.assert_allclose(sd, ref, atol=0.01)


def test_contains_and_gradients(setup):
    _, fk, body, T = setup
    t = 20
    c = T[t, LINK_NAMES.index("chest"), :3, 3]
    far = c + torch.tensor([0.0, 5.0, 0.0], dtype=torch.float64)
    inside = body.contains(torch.stack([c, far])[None], T[t])
    assert inside.tolist() == [[True, False]] or inside.tolist() == [True, False]
    pts = (
        c + 0.3 * torch.randn(5, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    ).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: body.signed_distance(x, T[t]), (pts,))
    # no NaN gradient at a shape's exact centre
    centre = c.clone().requires_grad_(True)
    body.signed_distance(centre[None], T[t]).sum().backward()
    assert torch.isfinite(centre.grad).all()
    with pytest.raises(ValueError, match="points"):
        body.signed_distance(torch.zeros(4, 2), T[t])
    with pytest.raises(ValueError, match="T_world_link"):
        body.posed_vertices(np.eye(4))
