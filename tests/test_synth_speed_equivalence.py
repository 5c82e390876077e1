"""The generator's speed-ups change no output: a tiny dataset's annotations, bit for bit.

The pinned SHA-256 digests in ``fixtures/synth_annotation_digests.json`` were computed with the
generator of main at commit 1d383d7 (before the per-action and per-actor caches: clips resampled
once per process, the kept motion draw's link transforms reused by the arrays and the room) by
:func:`annotation_digests` on the dataset of :data:`CFG`. Images are not pinned (the renderer
has its own tolerance-based equivalence tests).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from egogeom.synth.generate import generate_dataset

FIXTURE = Path(__file__).parent / "fixtures" / "synth_annotation_digests.json"
SEED = 3
CFG = dict(n_actors=2, sessions=1, actions=3, frames=(7, 9), resolution=32)


def annotation_digests(root: Path) -> dict[str, str]:
    """SHA-256 of every npz array (dtype, shape and bytes) and of every other non-image file."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.suffix == ".npz":
            with np.load(p) as z:
                for k in sorted(z.files):
                    a = z[k]
                    head = str(a.dtype).encode() + str(a.shape).encode()
                    out[f"{rel}:{k}"] = hashlib.sha256(head + a.tobytes()).hexdigest()
        elif p.is_file() and p.suffix != ".jpg":
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_annotations_match_main_1d383d7(tmp_path: Path) -> None:
    generate_dataset(tmp_path / "d", "tiny", SEED, workers=1, progress=False, **CFG)
    got = annotation_digests(tmp_path / "d")
    want = json.loads(FIXTURE.read_text(encoding="utf-8"))
    assert sorted(got) == sorted(want)
    differ = [k for k in want if got[k] != want[k]]
    assert differ == []
