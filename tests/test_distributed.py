"""DDP: two gloo processes under torchrun train the tiny first stage and end with the same
weights, having seen different shards of the data."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import torch
from test_training_support import toy_root

from egogeom_models.distributed import all_reduce_mean, gather_objects, init_distributed, is_main

WORKER = textwrap.dedent(
    """
    import dataclasses, json, sys
    from pathlib import Path
    import torch
    from egogeom_models.config import preset
    from egogeom_models.distributed import cleanup, init_distributed
    from egogeom_models.training import train

    root, out = Path(sys.argv[1]), Path(sys.argv[2])
    info = init_distributed("cpu")
    base = preset("tiny")
    data = dataclasses.replace(base.data, root=root, test_actors=("actor02",))
    cfg = dataclasses.replace(base, data=data, out=out / "run", max_steps=3)
    res = train(cfg, dist_info=info)
    params = {k: v.detach() for k, v in res.module.named_parameters()}
    torch.save(params, out / f"rank{info.rank}.pt")
    (out / f"rank{info.rank}.json").write_text(json.dumps({
        "backend": info.backend, "world": info.world_size,
        "losses": [h["loss"] for h in res.history],
    }))
    cleanup()
    """
)


def test_two_gloo_ranks_hold_the_same_weights(tmp_path: Path) -> None:
    root = toy_root(tmp_path, n_actors=3, n_frames=8, images=True)
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
        str(script), str(root), str(tmp_path),
    ]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    meta = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert all(m["backend"] == "gloo" and m["world"] == 2 for m in meta)
    assert len(meta[0]["losses"]) == len(meta[1]["losses"]) == 3
    assert meta[0]["losses"] != meta[1]["losses"]  # different shards of the data ...
    w0, w1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert w0.keys() == w1.keys()
    for k in w0:  # ... and yet one model: gradients were averaged
        assert torch.equal(w0[k], w1[k]), k
    # rank 0 alone checkpoints; the checkpoint holds those weights
    blob = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)
    assert blob["progress"]["global_step"] == 3
    assert all(torch.equal(blob["model"][k], w0[k]) for k in w0)


def test_single_process_helpers_are_identities() -> None:
    info = init_distributed("cpu")
    assert (info.world_size, info.rank, info.backend) == (1, 0, None) and is_main()
    assert all_reduce_mean({"a": 1.5}) == {"a": 1.5}
    assert gather_objects(3) == [3]
    assert info.device == torch.device("cpu")
