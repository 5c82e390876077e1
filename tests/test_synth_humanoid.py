"""Actors and the humanoid body model they make."""

import numpy as np
import pytest

from egogeom.synth.actor import Actor, sample_actor
from egogeom.synth.humanoid import humanoid_model


def test_default_body_size_matches_design():
    m = humanoid_model()
    assert m.standing_height == pytest.approx(1.62, abs=0.01)
    assert m.head_radius == pytest.approx(0.41 * 0.25)
    # the right hip is at +z (the body's right), the face looks along +x
    assert m.joint("right_hip").origin[2] > 0 > m.joint("left_hip").origin[2]
    big = humanoid_model(Actor(scale=1.1))
    assert big.standing_height == pytest.approx(1.1 * m.standing_height, rel=1e-9)


def test_actor_validation_and_sampling():
    with pytest.raises(ValueError, match="Actor.scale"):
        Actor(scale=0.0)
    with pytest.raises(ValueError, match="palette"):
        Actor(palette=((0.0, 0.0, 0.0),))
    a = sample_actor(np.random.default_rng(5), 3)
    assert a == sample_actor(np.random.default_rng(5), 3)
    assert a.id == 3
    scales = [sample_actor(np.random.default_rng(s), s).scale for s in range(40)]
    assert 0.85 <= min(scales) and max(scales) <= 1.15 and max(scales) - min(scales) > 0.15
    for c in a.palette:
        assert all(0.0 <= v <= 1.0 for v in c)
