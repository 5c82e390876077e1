"""Pretrained trunk weights (egogeom_models.nn.pretrained): sources resolved from the caches of
torchvision and the Hugging Face hub laid out as those libraries lay them out, loaded only when a
fresh run starts; runs that outlive their source still evaluate and resume; the source is no part
of a run's identity or a cache's hash; the paper-trunk warning; table labels.

Nothing here downloads: every test that could reach a hub runs with HF_HUB_OFFLINE=1 or
``download=False``, on caches in temporary folders.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
import warnings
from pathlib import Path

import pytest
import torch
import torchvision
from test_training_support import toy_root

from egogeom_models.cache_store import config_hash
from egogeom_models.caching import cross_train_cache
from egogeom_models.cli import main
from egogeom_models.config import experiment, learned_from, preset, to_dict
from egogeom_models.config.presets.baselines import baseline_experiment
from egogeom_models.config.presets.stereo import stereo_experiment
from egogeom_models.models.egoposeformer import egoposeformer_config
from egogeom_models.nn import ResNetTrunk, TrunkConfig
from egogeom_models.nn.pretrained import (
    PAPER_WEIGHTS,
    load_pretrained,
    parse_source,
    resolve_source,
)
from egogeom_models.registry import build_model
from egogeom_models.training import read_jsonl, train
from egogeom_models.training.evaluate import load_model

HAS_SAFETENSORS = importlib.util.find_spec("safetensors") is not None
TINY_TRUNK = TrunkConfig("resnet18", width=8, blocks=(1, 1, 1))  # the tiny preset's


@pytest.fixture(autouse=True)
def empty_caches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Both libraries' caches in empty temporary folders, the hub offline."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


def torchvision_layout(trunk: ResNetTrunk) -> dict[str, torch.Tensor]:
    """A trunk's state dict under torchvision's keys (its stem is conv1 + bn1)."""
    out = {}
    for k, v in trunk.state_dict().items():
        k = k.replace("stem.0.", "conv1.", 1) if k.startswith("stem.0.") else k
        k = k.replace("stem.1.", "bn1.", 1) if k.startswith("stem.1.") else k
        out[k] = v.clone()
    return out


def random_resnet18() -> dict[str, torch.Tensor]:
    torch.manual_seed(7)
    net = torchvision.models.resnet18(weights=None)
    with torch.no_grad():  # BN statistics other than the defaults, so that they are checked
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.normal_()
                m.running_var.uniform_(0.5, 2.0)
    return net.state_dict()


def assert_trunk_holds(trunk: ResNetTrunk, state: dict[str, torch.Tensor]) -> None:
    torch.testing.assert_close(trunk.stem[0].weight, state["conv1.weight"], rtol=0, atol=0)
    torch.testing.assert_close(trunk.stem[1].running_mean, state["bn1.running_mean"])
    for k, v in trunk.state_dict().items():
        if k.startswith("layer"):
            torch.testing.assert_close(v, state[k], rtol=0, atol=0)


def hf_snapshot(cache: Path, repo: str, filename: str) -> Path:
    """Where huggingface_hub keeps ``repo``'s ``filename`` at ``main``: the ref names a commit,
    the commit's snapshot folder holds the file."""
    commit = "0123456789abcdef0123456789abcdef01234567"
    folder = cache / ("models--" + repo.replace("/", "--"))
    (folder / "refs").mkdir(parents=True)
    (folder / "refs" / "main").write_text(commit)
    (folder / "snapshots" / commit).mkdir(parents=True)
    return folder / "snapshots" / commit / filename


def write_state(path: Path, state: dict[str, torch.Tensor]) -> None:
    if path.suffix == ".safetensors":
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in state.items()}, str(path))
    else:
        torch.save(state, path)


# ------------------------------------------------------------------------------ sources
def test_parse_source() -> None:
    assert parse_source("torchvision:IMAGENET1K_V2") == ("torchvision", "IMAGENET1K_V2")
    assert parse_source(PAPER_WEIGHTS) == ("timm", "resnet50.fb_swsl_ig1b_ft_in1k")
    assert parse_source("/models/r50.pth") == ("file", "/models/r50.pth")
    assert parse_source("C:/models/r50.pth") == ("file", "C:/models/r50.pth")
    with pytest.raises(ValueError, match="names no timm weights"):
        parse_source("timm:")


def test_torchvision_source_is_torchvisions_cache_file(tmp_path: Path) -> None:
    state = random_resnet18()
    # torchvision's own cache: $TORCH_HOME/hub/checkpoints/<the url's file name>
    folder = tmp_path / "torch" / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    torch.save(state, folder / "resnet18-f37072fd.pth")  # ResNet18_Weights.IMAGENET1K_V1
    trunk = ResNetTrunk(TrunkConfig("resnet18", weights="torchvision:IMAGENET1K_V1"))
    loaded = load_pretrained(trunk, download=False)
    file = folder / "resnet18-f37072fd.pth"
    assert loaded == [f"ResNetTrunk: torchvision:IMAGENET1K_V1 ({file})"]
    assert_trunk_holds(trunk, state)
    # DEFAULT is the newest member: for ResNet-18 that is V1 too
    assert resolve_source("torchvision:DEFAULT", "resnet18", download=False) == file
    with pytest.raises(ValueError, match="not a ResNet18_Weights member"):
        resolve_source("torchvision:IMAGENET1K_V9", "resnet18", download=False)


@pytest.fixture(params=["huggingface_hub", "cache layout"])
def hub(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """The hub cache read through huggingface_hub, or (without it) by its layout."""
    if request.param == "huggingface_hub":
        pytest.importorskip("huggingface_hub")
    else:
        monkeypatch.setitem(sys.modules, "huggingface_hub", None)  # as if not installed
    return str(request.param)


@pytest.mark.parametrize(
    "filename",
    [
        "pytorch_model.bin",
        pytest.param(
            "model.safetensors",
            marks=pytest.mark.skipif(not HAS_SAFETENSORS, reason="safetensors not installed"),
        ),
    ],
)
def test_timm_source_is_the_hub_cache_file(tmp_path: Path, hub: str, filename: str) -> None:
    # timm's ResNets keep torchvision's state-dict keys: a torchvision state dict stands in
    state = random_resnet18()
    path = hf_snapshot(tmp_path / "hf", "timm/resnet18.a1_in1k", filename)
    write_state(path, state)
    trunk = ResNetTrunk(TrunkConfig("resnet18", weights="timm:resnet18.a1_in1k"))
    assert load_pretrained(trunk) == [f"ResNetTrunk: timm:resnet18.a1_in1k ({path})"]
    assert_trunk_holds(trunk, state)


def test_timm_resnet_keys_are_torchvisions() -> None:
    timm = pytest.importorskip("timm")
    for arch in ("resnet18", "resnet50"):
        ours = torchvision.models.get_model(arch, weights=None).state_dict()
        theirs = timm.create_model(arch, pretrained=False).state_dict()
        assert {k: v.shape for k, v in theirs.items()} == {k: v.shape for k, v in ours.items()}
    trunk = ResNetTrunk(TrunkConfig("resnet50"))
    trunk.load_state(theirs, "timm resnet50")
    assert_trunk_holds(trunk, theirs)


def test_missing_named_sources_fail_in_one_line_naming_file_and_folder(
    tmp_path: Path, hub: str
) -> None:
    trunk = ResNetTrunk(TrunkConfig("resnet50", weights=PAPER_WEIGHTS))  # building reads nothing
    with pytest.raises(FileNotFoundError) as err:
        load_pretrained(trunk)
    msg = str(err.value)
    first = "model.safetensors" if HAS_SAFETENSORS else "pytorch_model.bin"
    assert "\n" not in msg
    assert str(tmp_path / "hf") in msg and "HF_HUB_OFFLINE" in msg
    assert f"put {first} of timm/resnet50.fb_swsl_ig1b_ft_in1k there" in msg
    with pytest.raises(FileNotFoundError) as err:
        resolve_source("torchvision:IMAGENET1K_V2", "resnet50", download=False)
    msg = str(err.value)
    assert "\n" not in msg and str(tmp_path / "torch" / "hub" / "checkpoints") in msg
    assert "resnet50-11ad3fa6.pth" in msg  # ResNet50_Weights.IMAGENET1K_V2's file


def test_train_cli_reports_a_missing_source_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = toy_root(tmp_path, n_actors=2, n_frames=4, images=True)
    args = ["--data.root", str(root), "--data.test-actors", "actor01", "--out", str(tmp_path / "r")]
    weights = ["--model.trunk.weights", "timm:resnet18.a1_in1k"]
    assert main(["train", "tiny", *args, *weights, "--max-steps", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("egogeom-models: error: weights: timm:resnet18.a1_in1k")
    assert "\n" not in err and str(tmp_path / "hf") in err


# ------------------------------------------------------------------------- runs and caches
def tiny_run(root: Path, out: Path, weights: str | None, **kw: object):
    base = preset("tiny")
    model = dataclasses.replace(
        base.model, trunk=dataclasses.replace(base.model.trunk, weights=weights)
    )
    data = dataclasses.replace(base.data, root=root, test_actors=("actor02",))
    # a vanishing learning rate: the trained convolutions stay the loaded ones
    optim = dataclasses.replace(base.optim, epochs=1, lr=1e-12)
    return dataclasses.replace(base, model=model, data=data, optim=optim, out=out, **kw)


def test_run_outlives_its_weights_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = toy_root(tmp_path, n_actors=3, n_frames=8, images=True)
    torch.manual_seed(3)
    state = torchvision_layout(ResNetTrunk(TINY_TRUNK))
    weights = tmp_path / "tiny_r18.pth"
    torch.save(state, weights)
    cfg = tiny_run(root, tmp_path / "run", str(weights), max_steps=2)
    res = train(cfg)
    assert res.global_step == 2
    conv = res.module.trunk.stem[0].weight.detach()
    torch.testing.assert_close(conv, state["conv1.weight"])  # loaded, then (barely) trained
    log = read_jsonl(tmp_path / "run" / "log.jsonl")
    assert [r["loaded"] for r in log if r["kind"] == "pretrained"] == [
        [f"trunk: {weights} ({weights})"]
    ]
    weights.unlink()
    ckpt = tmp_path / "run" / "checkpoints" / "last.pt"
    model, _ = load_model(ckpt)  # builds without the file and holds the trained weights
    torch.testing.assert_close(model.trunk.stem[0].weight, conv)
    capsys.readouterr()
    assert main(["evaluate", "--checkpoint", str(ckpt)]) == 0
    table = capsys.readouterr().out
    assert "| egowholebody |" in table and "Config" not in table  # the method, not the class
    # resume: the source is gone (or named differently): neither is read nor compared
    more = train(dataclasses.replace(cfg, max_steps=3, resume=True))
    assert more.global_step == 3
    moved = tiny_run(root, tmp_path / "run", "timm:not-cached", max_steps=4, resume=True)
    assert train(moved).global_step == 4
    assert [r["kind"] for r in read_jsonl(tmp_path / "run" / "log.jsonl")].count("pretrained") == 1


def test_weight_source_is_no_part_of_identity_or_cache_hash() -> None:
    def cache_hash(cfg) -> str:
        return config_hash(learned_from(to_dict(cfg), ("model", "data", "optim", "seed")))

    for cfg in (
        preset("cpu"),
        experiment("paper").backbone,
        stereo_experiment("tiny").backbone,
        dataclasses.replace(preset("tiny"), model=egoposeformer_config("tiny")),  # fpn.trunk
    ):
        hashes = set()
        for weights in (None, "/a/r18.pth", "/b/r18.pth", "torchvision:IMAGENET1K_V1"):
            m = cfg.model
            if hasattr(m, "fpn"):
                trunk = dataclasses.replace(m.fpn.trunk, weights=weights)
                m = dataclasses.replace(m, fpn=dataclasses.replace(m.fpn, trunk=trunk))
            else:
                m = dataclasses.replace(m, trunk=dataclasses.replace(m.trunk, weights=weights))
            hashes.add(cache_hash(dataclasses.replace(cfg, model=m)))
        assert len(hashes) == 1, cfg.model
    # the source is still in the config itself (config.json, the checkpoint)
    d = to_dict(tiny_run(Path("."), Path("o"), "/a/r18.pth"))
    assert d["model"]["trunk"]["weights"] == "/a/r18.pth"
    # and what else the trunk says still counts
    other = dataclasses.replace(preset("cpu").model, trunk=TrunkConfig("resnet18", width=16))
    assert cache_hash(dataclasses.replace(preset("cpu"), model=other)) != cache_hash(preset("cpu"))


def test_every_cross_training_fold_starts_from_the_weights(tmp_path: Path) -> None:
    root = toy_root(tmp_path, n_actors=3, n_frames=4, images=True)
    torch.manual_seed(5)
    weights = tmp_path / "tiny_r18.pth"
    torch.save(torchvision_layout(ResNetTrunk(TINY_TRUNK)), weights)
    cfg = tiny_run(root, tmp_path / "ct", str(weights), max_steps=1)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, cache_root=tmp_path / "c"))
    rep = cross_train_cache(cfg, k=2, final=False)
    assert sorted(rep.trained_on) == ["fold0", "fold1"]
    for run in ("fold0", "fold1"):
        kinds = [r["kind"] for r in read_jsonl(tmp_path / "ct" / run / "log.jsonl")]
        assert kinds.count("pretrained") == 1, run
    # the caches stay fresh for the same config with the source moved: nothing is retrained
    weights.unlink()
    moved = dataclasses.replace(
        cfg,
        model=dataclasses.replace(cfg.model, trunk=dataclasses.replace(TINY_TRUNK, weights="x")),
    )
    again = cross_train_cache(moved, k=2, final=False)
    assert again.written == {"fold0": [], "fold1": []}


# ------------------------------------------------------------------------ presets, warning
def test_paper_presets_name_the_papers_weights_and_build_without_them() -> None:
    mono = experiment("paper").backbone
    assert mono.model.trunk == TrunkConfig("resnet50", weights=PAPER_WEIGHTS)
    assert stereo_experiment("paper").backbone.model.trunk.weights == PAPER_WEIGHTS
    for stage, cfg in baseline_experiment(
        "paper"
    ).items():  # ResNet-18 trunks: no ResNet-50 weights
        trunk = getattr(cfg.model, "trunk", None) or cfg.model.fpn.trunk
        assert trunk.arch != "resnet50" and trunk.weights is None, stage
    build_model(mono.model)  # the empty, offline cache is never looked at


def test_random_paper_trunk_warns_when_training_starts(tmp_path: Path) -> None:
    root = toy_root(tmp_path, n_actors=3, n_frames=4, images=True)
    cfg = tiny_run(root, tmp_path / "r50", None, max_steps=1)
    r50 = dataclasses.replace(cfg.model, trunk=TrunkConfig("resnet50"), head_hidden=8)
    cfg = dataclasses.replace(cfg, model=r50)
    with pytest.warns(UserWarning, match="randomly initialised ResNet-50 .*--model.trunk.weights"):
        train(cfg)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        assert train(dataclasses.replace(cfg, max_steps=2, resume=True)).global_step == 2
        # a small trunk, or a paper trunk with weights: no warning either
        load_pretrained(ResNetTrunk(TrunkConfig("resnet18")))
        path = tmp_path / "r50_trunk.pth"
        torch.save(torchvision_layout(ResNetTrunk(TrunkConfig("resnet50"))), path)
        assert len(load_pretrained(ResNetTrunk(TrunkConfig("resnet50", weights=str(path))))) == 1
    assert [str(w.message) for w in seen if "randomly initialised" in str(w.message)] == []
