"""Analytic body solids: ray entries, segment tests, tile culling, the rigid-head shortcut."""

import numpy as np
import pytest
import torch

from egogeom.synth.actor import sample_actor
from egogeom.synth.body import _tensors, primitive_signed_distance
from egogeom.synth.clips import load_clip
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.shapes import BodyShapes, RayTiles, segments_blocked


@pytest.fixture(scope="module")
def posed():
    actor = sample_actor(np.random.default_rng(4), 4)
    fk = HumanoidFK(actor, dtype=torch.float64)
    T = fk.link_transforms(load_clip("cartwheel", dtype=torch.float64)).numpy()
    prims = fk.model.all_primitives
    return BodyShapes.from_primitives(prims), T, _tensors(prims, torch.float64, "cpu")


def _rays(shapes, Tf, n, seed, origin):
    rng = np.random.default_rng(seed)
    ps = shapes.posed(Tf)
    target = ps.centre[rng.integers(shapes.n, size=n)] + rng.normal(0, 0.08, (n, 3))
    d = target - origin
    return ps, d / np.linalg.norm(d, axis=1, keepdims=True)


def _march(origin, d, Tf, tp, t_max=3.0, n=3001):
    """First t along each ray where a point is inside a solid (exact signed distance)."""
    ts = np.linspace(0.0, t_max, n)
    pts = origin + ts[None, :, None] * d[:, None]
    sd = (
        primitive_signed_distance(torch.from_numpy(pts.reshape(-1, 3)), torch.from_numpy(Tf), tp)
        .min(-1)
        .values.numpy()
        .reshape(len(d), n)
    )
    inside = sd <= 0
    return np.where(inside.any(1), ts[inside.argmax(1)], np.inf), inside, ts


@pytest.mark.slow  # 14-50 s: make test-all (CI) runs it
@pytest.mark.parametrize("frame", [0, 25, 50])
def test_entries_normals_and_link_points_are_exact(posed, frame):
    shapes, T, tp = posed
    origin = np.array([0.7, 1.1, 0.4])
    ps, d = _rays(shapes, T[frame], 300, frame, origin)
    hits = ps.intersect(origin, d)
    first, inside, ts = _march(origin, d, T[frame], tp)
    assert (np.isfinite(first) == np.isfinite(hits.t)).all()
    both = np.isfinite(hits.t)
    assert both.mean() > 0.3
    assert np.abs(first[both] - hits.t[both]).max() < 1.5e-3  # the march's step
    x = origin + hits.t[both, None] * d[both]
    sd = primitive_signed_distance(torch.from_numpy(x), torch.from_numpy(T[frame]), tp)
    sd = sd.min(-1).values
    assert float(sd.abs().max()) < 1e-9  # on the surface
    # the hit point back from its link frame
    link = shapes.link[hits.prim[both]]
    Tl = T[frame][link]
    back = (Tl[:, :3, :3] @ hits.link_point[both][..., None])[..., 0] + Tl[:, :3, 3]
    np.testing.assert_allclose(back, x, atol=1e-12)
    assert (np.einsum("ij,ij->i", hits.normal[both], d[both]) < 1e-9).all()  # faces the ray
    # segments: blocked exactly where the march finds a solid before t_max
    t_max = np.full(len(d), 1.0)
    ref = inside[:, ts < 1.0].any(1)
    assert (ps.blocked_from(origin, d, t_max) == ref).all()
    frame_ids = np.zeros(len(d), dtype=np.int64)
    many = shapes.posed(T[frame][None])
    assert (segments_blocked(many, frame_ids, np.tile(origin, (len(d), 1)), d, t_max) == ref).all()


def test_tile_culling_gives_the_same_hits(posed):
    shapes, T, _ = posed
    origin = np.array([0.0, 1.5, 0.0])
    rng = np.random.default_rng(0)
    # a 64 x 64 "image" of rays around -y (looking down at the body)
    u, v = np.meshgrid(np.linspace(-1.2, 1.2, 64), np.linspace(-1.2, 1.2, 64))
    d = np.stack([u.ravel(), -np.ones(u.size), v.ravel()], -1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pixel = np.arange(len(d))
    keep = rng.random(len(d)) < 0.8
    for frame in (0, 30):
        ps = shapes.posed(T[frame])
        ref = ps.intersect(origin, d)
        tiles = RayTiles.pixel_tiles(d, pixel, 64, 4)
        got = ps.intersect(origin, d, tiles=tiles)
        np.testing.assert_array_equal(got.prim, ref.prim)
        np.testing.assert_allclose(got.t[np.isfinite(ref.t)], ref.t[np.isfinite(ref.t)])
        # a subset of the tiles (shadow rays of some pixels) and two sets concatenated
        sub = tiles.subset(keep, d[keep])
        both = RayTiles.concat([sub, sub])
        dd = np.concatenate([d[keep], d[keep]])
        tm = np.full(len(dd), 2.0)
        np.testing.assert_array_equal(
            ps.blocked_from(origin, dd, tm, tiles=both), ps.blocked_from(origin, dd, tm)
        )
        skip = shapes.link == 2  # leave the head out
        no_head = ps.intersect(origin, d, tiles=tiles, skip=skip)
        assert not np.isin(no_head.prim, np.flatnonzero(skip)).any()
