"""The generator's renderer: the faster arithmetic against the previous one kept as reference
(``ShapeRenderer.render(reference=True)``, ``PosedShapes.intersect(exact=True)``)."""

from __future__ import annotations

import numpy as np
import pytest

from egogeom.io import layout
from egogeom.synth.action import _renderer, action_arrays, action_lighting, action_motion
from egogeom.synth.actor_kit import actor_kit
from egogeom.synth.humanoid import LINK_NAMES
from egogeom.synth.plan import plan_dataset, sequence_actions
from egogeom.synth.presets import get_preset
from egogeom.synth.shapes import _cone_test, _origin_entries, _pair_entries

SEED = 3


def test_cone_test_keeps_every_pair_the_exact_test_keeps():
    rng = np.random.default_rng(0)
    n, S = 300, 80
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    w = rng.normal(size=(S, 3))
    w /= np.linalg.norm(w, axis=-1, keepdims=True)
    cosang = axis @ w.T
    alpha = rng.uniform(0.0, 1.5, S)
    alpha[:3] = np.pi  # origin inside those spheres
    half = rng.uniform(0.0, 0.3, n)
    half[:5] = rng.uniform(1.6, 3.0, 5)  # wide cones: alpha + half can pass pi
    # pairs right on the boundary: the sphere's direction at exactly alpha + half
    k = np.arange(40)
    cosang[k, 10 + k] = np.cos(alpha[10 + k] + half[k])
    got = _cone_test(cosang, alpha, half)
    angle = np.arccos(np.clip(cosang, -1.0, 1.0))
    limit = np.minimum(alpha[None] + half[:, None], np.pi)
    assert got[angle <= limit].all()  # a superset of the exact pairs
    assert got[k, 10 + k].all()
    assert not got[angle > limit + 1e-6].any()  # and not more than a sliver beyond
    assert got[:, :3].all()


def _scene_pair(resolution: int, actor: int):
    """One action's renderer inputs: (renderer, kit, arrays, lighting, spec, preset)."""
    preset = get_preset(
        "tiny", n_actors=3, sessions=1, actions=1, frames=(8, 8), resolution=resolution
    )
    plan = plan_dataset(preset, SEED)
    spec = plan[actor]
    kit = actor_kit(preset, SEED, spec.actor)
    motion = action_motion(preset, SEED, spec)
    ren = _renderer(preset, SEED, sequence_actions(plan, spec))
    arrays = action_arrays(preset, SEED, spec, motion, kit)
    return ren, kit, arrays, action_lighting(preset, SEED, spec, ren.room), spec, preset


def _render(ren, kit, arrays, light, preset, t: int, reference: bool):
    T_link = arrays["T_world_link"].numpy()
    views = [
        (
            arrays["poses"][v][t].astype(np.float64),
            kit.rays[v.split("_")[1]],
            kit.head_hits[v.split("_")[1]],
        )
        for v in layout.VIEWS
    ]
    masks: list[np.ndarray] = []
    images = ren.render(
        kit.shapes.posed(T_link[t]),
        kit.albedo,
        views,
        light[t],
        vignetting=preset.vignetting,
        noise_std=preset.noise_std,
        rng=np.random.default_rng(t),
        rigid=kit.rigid,
        body_masks=masks,
        reference=reference,
    )
    return images, masks


@pytest.mark.parametrize(
    ("resolution", "actor", "frames"),
    [(96, 0, (0, 3, 7)), (96, 1, (2, 5)), (96, 2, (4,)), (256, 1, (6,))],
)
def test_fast_render_matches_the_reference(resolution, actor, frames):
    ren, kit, arrays, light, spec, preset = _scene_pair(resolution, actor)
    for t in frames:
        new, new_masks = _render(ren, kit, arrays, light, preset, t, reference=False)
        ref, ref_masks = _render(ren, kit, arrays, light, preset, t, reference=True)
        assert len(new) == len(ref) == 2
        for a, b, ma, mb in zip(new, ref, new_masks, ref_masks, strict=True):
            assert a.shape == b.shape == (resolution, resolution, 3)
            diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
            close = (diff <= 1).all(axis=-1).mean()
            print(f"{resolution} px actor {actor} frame {t}: max diff {diff.max()}, {close:.5f}")
            assert close >= 0.999
            assert (ma == mb).all()
            assert mb.any()  # the body is in view: the body path is exercised
        # the images show something (not two equal black frames)
        assert new[0].std() > 5.0


def test_origin_entries_equal_the_pair_entries():
    preset = get_preset("tiny", n_actors=1, sessions=1, actions=1, frames=(8, 8), resolution=48)
    kit = actor_kit(preset, SEED, 0)
    rng = np.random.default_rng(1)
    T_link = np.broadcast_to(np.eye(4), (len(LINK_NAMES), 4, 4)).copy()
    T_link[:, :3, 3] = [0.0, 1.0, 0.0]
    body = kit.shapes.posed(T_link)
    origin = np.array([0.3, 1.2, 2.0])
    P = len(body.centre)
    prim = rng.integers(0, P, 5000)
    d = body.centre[prim] + rng.normal(scale=0.02, size=(5000, 3)) - origin
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    fast = _origin_entries(kit.shapes, body.centre, body.axes, prim, origin, d, 0.0)
    ref = _pair_entries(kit.shapes, body.centre[prim], body.axes[prim], prim, origin, d, 0.0)
    assert np.isfinite(ref).mean() > 0.5  # most rays aimed at their primitive hit it
    for kind in np.unique(kit.shapes.kind):  # capsules, spheres and boxes among the hits
        assert np.isfinite(ref[kit.shapes.kind[prim] == kind]).any()
    assert np.array_equal(fast, ref)
