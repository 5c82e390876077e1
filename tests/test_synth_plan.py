"""Presets, random streams and the dataset plan (splicing, shards)."""

import numpy as np
import pytest

from egogeom.synth.action import motion_draw
from egogeom.synth.clips import CLIP_NAMES
from egogeom.synth.motion_augment import UPRIGHT_CLIPS
from egogeom.synth.plan import actor_digits, parse_shard, plan_dataset, select_shard
from egogeom.synth.presets import PRESETS, get_preset
from egogeom.synth.seeds import seed_sequence


def test_presets_sizes():
    tiny, small, paper = (PRESETS[k] for k in ("tiny", "small", "paper"))
    n_tiny = sum(s.n_frames for s in plan_dataset(tiny, 0))
    assert 100 <= n_tiny <= 600 and 64 <= tiny.resolution <= 96
    assert (small.n_actors, small.sessions, small.resolution) == (14, 2, 128)
    assert min(sum(s.n_frames for s in plan_dataset(small, seed)) for seed in range(3)) >= 8000
    assert paper.resolution == 256 and paper.n_actions > small.n_actions
    assert tiny.fps == small.fps == paper.fps == 30.0


def test_plan_uses_every_clip_and_is_deterministic():
    plan = plan_dataset(PRESETS["small"], 3)
    assert {s.clips[0] for s in plan} == set(CLIP_NAMES)
    assert plan == plan_dataset(PRESETS["small"], 3)
    assert plan != plan_dataset(PRESETS["small"], 4)
    assert [s.index for s in plan] == list(range(len(plan)))
    for s in plan:
        assert s.sequence == f"actor{s.actor:02d}_seq{s.session}"
        assert s.name.startswith(f"{s.slot:02d}_") and "-".join(s.clips) in s.name
        assert 1 <= len(s.clips) <= 3 and 100 <= s.n_frames <= 140
    # the resolution does not change the plan
    assert plan_dataset(get_preset("small", resolution=64), 3) == plan


def test_shards_partition_the_plan():
    plan = plan_dataset(PRESETS["small"], 0)
    parts = [select_shard(plan, (k, 5)) for k in range(5)]
    assert sorted(s.index for p in parts for s in p) == list(range(len(plan)))
    assert all(s.index % 5 == k for k, p in enumerate(parts) for s in p)
    assert parse_shard("2/4") == (2, 4)
    for bad in ("4/4", "-1/2", "1", "a/b", "0/0"):
        with pytest.raises(ValueError, match="shard"):
            parse_shard(bad)


def test_preset_validation():
    with pytest.raises(ValueError, match="preset"):
        get_preset("huge")
    with pytest.raises(ValueError, match="frames"):
        get_preset("tiny", frames=(10, 5))
    with pytest.raises(ValueError, match="resolution"):
        get_preset("tiny", resolution=0)
    assert get_preset("tiny", frames=20).frames == (20, 20)
    with pytest.raises(ValueError, match="seed"):
        seed_sequence(-1)


def test_seed_streams_are_independent_of_order():
    a = seed_sequence(5, 3, 1, 2).generate_state(4)
    assert np.array_equal(a, seed_sequence(5, 3, 1, 2).generate_state(4))
    assert not np.array_equal(a, seed_sequence(5, 3, 2, 1).generate_state(4))
    assert not np.array_equal(a, seed_sequence(6, 3, 1, 2).generate_state(4))


def test_generator_splices_and_augments_by_default(tmp_path):
    pre = get_preset("small")
    plan = plan_dataset(pre, 0)
    spliced = [s for s in plan if s.upper is not None]
    assert 0.1 < len(spliced) / len(plan) < 0.6
    for s in spliced:
        assert all(c in UPRIGHT_CLIPS for c in s.clips) and s.upper in UPRIGHT_CLIPS
        assert s.name.endswith(f"+{s.upper}") and s.upper != s.clips[0]
    assert all(s.upper is None for s in plan_dataset(get_preset("small", splice_prob=0.0), 0))
    with pytest.raises(ValueError, match="perturb_deg"):
        get_preset("tiny", perturb_deg=-1.0)
    # one small spliced action end to end: camera clearance kept, stored, checked
    cfg = dict(n_actors=6, sessions=1, actions=2, frames=20, resolution=32, clips=(1, 1))
    p = get_preset("tiny", **cfg)
    spec = next(s for s in plan_dataset(p, 3) if s.upper is not None)
    attempt, clearance = motion_draw(p, 3, spec)
    assert clearance >= p.min_clearance


def test_actor_names_past_100_actors_sort_as_their_numbers():
    # 2 digits up to 100 actors (the names of every dataset made so far), 3 beyond
    assert actor_digits(1) == actor_digits(100) == 2 and actor_digits(101) == 3
    plan = plan_dataset(get_preset("tiny", n_actors=150, actions=1), 0)
    names = list(dict.fromkeys(s.sequence for s in plan))
    assert names[:2] == ["actor000_seq1", "actor001_seq1"] and names[-1] == "actor149_seq1"
    assert sorted(names) == names and len(set(names)) == 150
    assert plan_dataset(get_preset("tiny", n_actors=12), 0)[-1].sequence == "actor11_seq1"
    with pytest.raises(ValueError, match="n_actors"):
        get_preset("tiny", n_actors=10_001)
