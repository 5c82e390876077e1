"""Looks of the synthetic data: outfits (patterns, sleeves, trousers, skin, hair), per-frame
lighting and camera response, room variety; each a Preset option recorded in synth.json."""

import json

import numpy as np
import pytest

from egogeom.synth.action import action_lighting, sequence_room
from egogeom.synth.actor_kit import actor_kit, actor_outfit
from egogeom.synth.appearance import (
    HAIR_STYLES,
    PLAIN,
    Garment,
    LookOptions,
    body_albedo,
    garment_albedo,
    hair_pieces,
    sample_outfit,
    skin_tone,
)
from egogeom.synth.generate import MANIFEST, ensure_manifest
from egogeom.synth.humanoid import LINK_NAMES, humanoid_model
from egogeom.synth.plan import plan_dataset
from egogeom.synth.presets import get_preset
from egogeom.synth.scene import BRICKS, MOTTLED, STRIPES, Material, make_room, shade_materials
from egogeom.synth.shapes import BodyShapes

P = get_preset("tiny", resolution=48)


def test_outfits_are_deterministic_and_vary_between_actors():
    a = actor_outfit(P, 0, 3)
    assert a == actor_outfit(P, 0, 3) and a != actor_outfit(P, 1, 3)
    outfits = [actor_outfit(P, 0, k) for k in range(30)]
    patterns = {o.top.pattern for o in outfits} | {o.bottom.pattern for o in outfits}
    assert len(patterns) == 5  # plain, stripes, checks, print, dots all occur
    assert len({o.hair_style for o in outfits}) == len(HAIR_STYLES)
    assert len({o.top.color_a for o in outfits}) == 30
    sleeves = [o.sleeve for o in outfits]
    assert 0.0 <= min(sleeves) < 0.2 and 0.8 < max(sleeves) <= 1.0
    trousers = [o.trouser for o in outfits]
    assert 0.25 <= min(trousers) and max(trousers) <= 1.0
    # skin: a wide range of tones (brightness of the lightest vs darkest drawn)
    lum = [sum(o.skin) / 3 for o in outfits]
    assert max(lum) - min(lum) > 0.4
    assert sum(skin_tone(0.0)) > 2.2 and sum(skin_tone(1.0)) < 0.6


def test_look_options_narrow_the_draws():
    rng = np.random.default_rng(0)
    opts = LookOptions(
        pattern_prob=0.0,
        sleeve=(1.0, 1.0),
        trouser=(0.5, 0.5),
        skin_tone=(0.9, 1.0),
        hair_styles=False,
    )
    for _ in range(20):
        o = sample_outfit(rng, opts)
        assert o.top.pattern == o.bottom.pattern == PLAIN
        assert o.sleeve == 1.0 and o.trouser == 0.5 and o.hair_style == HAIR_STYLES.index("short")
        assert sum(o.skin) / 3 < 0.35


def _arm_points(model, link, n=50):
    """Points on the surface of a link's capsule, in the link frame, from top to bottom."""
    p = model.primitive(link)
    y = np.linspace(-0.01, -2 * p.half_length - 0.02, n) + p.centre[1] + p.half_length
    return np.stack([np.full(n, p.radius), y, np.zeros(n)], -1)


def test_sleeves_and_trousers_cover_their_share():
    model = humanoid_model()
    shapes = BodyShapes.from_primitives(model.all_primitives)
    white, red = (1.0, 1.0, 1.0), (1.0, 0.0, 0.0)
    for sleeve in (0.0, 0.3, 1.0):
        outfit = sample_outfit(np.random.default_rng(1), LookOptions(pattern_prob=0.0))
        outfit = type(outfit)(skin=white, top=Garment(PLAIN, red, red), sleeve=sleeve, hair_style=0)
        covered = []
        for link in ("right_shoulder", "right_elbow"):
            q = _arm_points(model, link)
            prim = np.full(len(q), [n == link for n in shapes.names].index(True))
            col = body_albedo(outfit, model, shapes, prim, q, np.full(len(q), 1e-3))
            covered.append(col[:, 1] < 0.5)  # red: the sleeve
        upper, fore = covered
        if sleeve == 0.0:
            assert not upper.any() and not fore.any()
        elif sleeve == 1.0:
            assert upper.all() and fore.all()
        else:  # about 30 % of the arm: most of the upper arm, none of the forearm
            assert upper[:10].all() and not upper[-5:].any() and not fore.any()


def test_patterns_vary_on_the_body_and_fade_when_too_fine():
    rng = np.random.default_rng(2)
    h, arc = rng.uniform(-0.3, 0.3, 2000), rng.uniform(-0.3, 0.3, 2000)
    p = np.stack([h, arc, np.zeros(2000)], -1)
    a, b = (0.9, 0.1, 0.1), (0.1, 0.1, 0.9)
    for kind in range(1, 5):
        g = Garment(kind, a, b, scale=0.05, duty=0.4, salt=3)
        sharp = garment_albedo(g, h, arc, p, np.full(2000, 1e-4))
        assert sharp.std(axis=0).max() > 0.1, kind  # the pattern shows
        blurred = garment_albedo(g, h, arc, p, np.full(2000, 5.0))
        assert blurred.std(axis=0).max() < 1e-9, kind  # a pixel far larger sees the mean


def test_hair_pieces_follow_the_style():
    model = humanoid_model()
    o = sample_outfit(np.random.default_rng(0))
    names = {
        s: [p.name for p in hair_pieces(model, type(o)(hair_style=HAIR_STYLES.index(s)))]
        for s in HAIR_STYLES
    }
    assert names["long"] == ["hair_back", "hair_right", "hair_left"]
    assert names["bun"] == ["hair_bun"] and names["short"] == [] == names["bald"]
    for p in hair_pieces(model, type(o)(hair_style=HAIR_STYLES.index("long"))):
        assert p.link == "neck"


def test_kit_cameras_stay_outside_the_hair():
    for actor in range(12):
        kit = actor_kit(P, 0, actor)
        hair = [i for i, n in enumerate(kit.shapes.names) if n.startswith("hair_")]
        for v in ("left", "right"):
            # the precomputed head hits (the head, neck and hair the camera sees, often none):
            # never at the camera (t > 5 cm)
            t = kit.head_hits[v].t
            assert t[np.isfinite(t)].min(initial=np.inf) > 0.05
        assert all(kit.shapes.link[i] == LINK_NAMES.index("neck") for i in hair)


def test_lighting_per_frame_is_smooth_and_an_option():
    plan = plan_dataset(P, 0)
    spec = plan[0]
    room = sequence_room(P, 0, [s for s in plan if s.sequence == spec.sequence])
    light = action_lighting(P, 0, spec, room)
    assert len(light) == spec.n_frames
    gains = np.array([lt.gain for lt in light])
    colours = np.array([lt.colour for lt in light])
    assert np.ptp(gains[:, 0]) > 0 and np.ptp(colours[:, 0]) > 0  # changes over the action
    assert np.abs(np.diff(gains, axis=0)).max() < 0.05  # smoothly
    again = action_lighting(P, 0, spec, room)
    assert all(np.array_equal(x.gain, y.gain) for x, y in zip(light, again, strict=True))
    flat = get_preset(P, light_jitter=0.0, exposure_jitter=0.0, white_balance=0.0)
    steady = action_lighting(flat, 0, spec, room)
    assert all(np.allclose(lt.gain, 1.0) for lt in steady)
    assert np.ptp(np.array([lt.colour for lt in steady]), axis=0).max() == 0.0


def test_room_variety_and_furniture_option():
    rooms = [make_room(s, n_furniture=(6, 6)) for s in range(12)]
    assert len({r.materials[0].kind for r in rooms}) >= 3  # floors
    assert len({r.materials[1].kind for r in rooms}) >= 3  # walls
    assert len({r.light_colour for r in rooms}) == 12
    assert len({round(r.light_intensity, 6) for r in rooms}) == 12
    bare = make_room(0, n_furniture=(0, 0))
    assert len(bare.materials) <= 4 + 3  # floor, walls, ceiling, maybe an accent, decorations
    rng = np.random.default_rng(0)
    p = np.stack([rng.uniform(-3, 3, 3000), rng.uniform(0, 3, 3000), np.zeros(3000)], -1)
    n = np.tile([0.0, 0.0, 1.0], (3000, 1))
    mats = tuple(
        Material(k, (0.8, 0.7, 0.6), (0.2, 0.2, 0.3), 0.3) for k in (STRIPES, MOTTLED, BRICKS)
    )
    for i in range(3):
        col = shade_materials(p, n, np.full(3000, i), mats)
        assert (col >= 0).all() and (col <= 1).all() and col.std(axis=0).max() > 0.05


def test_options_are_validated_and_recorded(tmp_path):
    with pytest.raises(ValueError, match="sleeve"):
        get_preset("tiny", sleeve=(0.8, 0.2))
    with pytest.raises(ValueError, match="pattern_prob"):
        get_preset("tiny", pattern_prob=1.5)
    with pytest.raises(ValueError, match="exposure_jitter"):
        get_preset("tiny", exposure_jitter=-0.1)
    with pytest.raises(ValueError, match="furniture"):
        get_preset("tiny", furniture=(5, 2))
    cfg = get_preset("tiny", sleeve=(0.2, 0.6), pattern_prob=0.5)
    ensure_manifest(tmp_path, cfg, 0)
    pre = json.loads((tmp_path / MANIFEST).read_text())["preset"]
    assert pre["sleeve"] == [0.2, 0.6] and pre["pattern_prob"] == 0.5
    assert {"skin_tone", "hair_styles", "light_jitter", "white_balance", "furniture"} <= set(pre)
