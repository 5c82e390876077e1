"""Packs the left views of a FRAME-layout dataset at 96 px into one npz for first_stage_loop.py.

    python docs/experiments/pack_left_views.py data/ablation-cpu left96.npz
    python docs/experiments/pack_left_views.py data/ablation-cpu right96.npz right

The optional third argument packs another view (``right``). Arrays: images (N, 3, 96, 96) uint8,
joints (N, 15, 3) Mo2Cap2 joints in that camera's frame (m), kk (N, 4)
fx fy cx cy, dd (N, 4) Kannala-Brandt k, actor (N,), action (N,) index within the sequence.
"""

import sys

import numpy as np
import torch

from egogeom.io import actor_of, list_sequences
from egogeom.io.dataset import FrameDataset, collate


def main(root: str, out: str, view: str = "left") -> None:
    ds = FrameDataset(root, list_sequences(root), views=(view,), images=True, image_size=(96, 96))
    loader = torch.utils.data.DataLoader(ds, batch_size=64, num_workers=2, collate_fn=collate)
    parts: dict[str, list] = {k: [] for k in ("images", "joints", "kk", "dd", "actor", "action")}
    for b in loader:
        p = b["cameras"].params()
        parts["images"].append(b["images"][:, 0, 0].numpy())
        parts["joints"].append(b["joints_cam"][:, 0, 0].numpy())
        parts["kk"].append(torch.stack([p["fx"], p["fy"], p["cx"], p["cy"]], -1).reshape(-1, 4))
        parts["dd"].append(p["k"].reshape(-1, 4))
        parts["actor"].append(np.array([int(actor_of(s)[5:]) for s in b["sequence"]]))
        parts["action"].append(np.array([int(a[:2]) for a in b["action"]]))
    np.savez(out, **{k: np.concatenate([np.asarray(x) for x in v]) for k, v in parts.items()})
    print(f"wrote {out}: {sum(len(x) for x in parts['actor'])} frames")


if __name__ == "__main__":
    main(*sys.argv[1:4])
