"""DDP: two gloo processes under torchrun train the tiny first stage and end with the same
weights, having seen different shards of the data; SyncBatchNorm only where it runs (CUDA, several
processes), with the plain model's state-dict keys."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from test_training_support import toy_root

from egogeom_models.config import preset
from egogeom_models.distributed import (
    DistInfo,
    all_reduce_mean,
    convert_sync_batchnorm,
    gather_objects,
    init_distributed,
    is_main,
    use_sync_batchnorm,
)
from egogeom_models.models import EgoWholeBody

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


@pytest.mark.slow  # 14-50 s: make test-all (CI) runs it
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


def test_sync_batchnorm_only_under_ddp_on_cuda() -> None:
    cuda, cpu = torch.device("cuda", 0), torch.device("cpu")
    assert use_sync_batchnorm(2, cuda) and use_sync_batchnorm(8, cuda)
    assert not use_sync_batchnorm(1, cuda)  # one process: nothing to synchronize
    assert not use_sync_batchnorm(2, cpu)  # gloo: SyncBatchNorm does not run on CPU
    assert not use_sync_batchnorm(2, cuda, enabled=False)


def test_sync_batchnorm_keeps_the_state_dict_of_the_plain_model() -> None:
    torch.manual_seed(0)
    model = EgoWholeBody(preset("tiny").model)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    n_bn = sum(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    assert n_bn > 0
    on_cpu = DistInfo(rank=0, world_size=2, device=torch.device("cpu"))
    assert convert_sync_batchnorm(model, on_cpu) is model
    assert not any(isinstance(m, torch.nn.SyncBatchNorm) for m in model.modules())
    # the conversion itself needs no GPU (a CUDA job is described, nothing runs on it)
    on_cuda = DistInfo(rank=0, world_size=2, device=torch.device("cuda", 0))
    params = {id(p) for p in model.parameters()}
    synced = convert_sync_batchnorm(model, on_cuda)
    assert sum(isinstance(m, torch.nn.SyncBatchNorm) for m in synced.modules()) == n_bn
    assert {id(p) for p in synced.parameters()} == params  # the optimizer's tensors stay
    state = synced.state_dict()
    assert list(state) == list(before) and all(torch.equal(state[k], before[k]) for k in before)
    plain = EgoWholeBody(preset("tiny").model)
    plain.load_state_dict(state)  # strict: a checkpoint of a synced run loads without DDP
