"""Pretrained weights for the ResNet trunks: a source names a state-dict file, and
:func:`load_pretrained` copies it into a model's trunks when a fresh training run starts.

A source (``TrunkConfig.weights``, ``--model.trunk.weights``) is one of

* ``torchvision:<member>``: a member of the torchvision weights enum of the trunk's architecture
  (``IMAGENET1K_V1``, ``IMAGENET1K_V2`` or ``DEFAULT`` of ``ResNet50_Weights``, ...). The file is
  the one torchvision itself caches: ``torch.hub.get_dir()/checkpoints/<file name of the member's
  url>`` (``$TORCH_HOME/hub/checkpoints``);
* ``timm:<name>``: the timm model ``<name>`` (``resnet50.fb_swsl_ig1b_ft_in1k``), i.e. the
  Hugging Face repository ``timm/<name>``, file ``model.safetensors`` (when ``safetensors`` is
  installed; else ``pytorch_model.bin``) in the Hugging Face hub cache (``$HF_HUB_CACHE``,
  default ``~/.cache/huggingface/hub``). timm itself is not needed: its plain ResNets keep
  torchvision's state-dict keys (``conv1``, ``bn1``, ``layer1..4``, ``fc``), so one loader reads
  both;
* anything else: the path of a local ``.pt``/``.pth`` (``torch.load(weights_only=True)``, a state
  dict or ``{"state_dict": ...}``) or ``.safetensors`` file.

A named source missing from its cache is downloaded into that cache (torch's downloader;
``huggingface_hub`` for timm, the ``timm`` extra), unless ``download=False`` or, for timm,
``HF_HUB_OFFLINE=1``. When that is not possible the error is one line that names the file and
the cache folder to put it in.

Building a model never reads a source: a run's checkpoints hold its trained weights, so
evaluating, resuming and caching work whether or not the source is still there, and the source
is no part of a run's identity nor of a cache's hash (:func:`egogeom_models.config.learned_from`).
"""

from __future__ import annotations

import importlib.util
import os
import urllib.parse
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import torch
from torch import Tensor, nn

from egogeom_models.nn.fpn import LightFPN
from egogeom_models.nn.trunk import ResNetTrunk, TrunkConfig

__all__ = [
    "PAPER_WEIGHTS",
    "SourceKind",
    "parse_source",
    "torch_checkpoint_dir",
    "hf_hub_cache_dir",
    "torchvision_file",
    "timm_file",
    "local_file",
    "resolve_source",
    "load_state_dict_file",
    "load_pretrained",
]

#: The pretrained ResNet-50 the paper's trunk fine-tunes (the FRAME reference's encoder).
PAPER_WEIGHTS = "timm:resnet50.fb_swsl_ig1b_ft_in1k"

SourceKind = Literal["torchvision", "timm", "file"]


def parse_source(spec: str) -> tuple[SourceKind, str]:
    """``"torchvision:IMAGENET1K_V2"`` -> ``("torchvision", "IMAGENET1K_V2")``, ``"timm:<name>"``
    -> ``("timm", "<name>")``, anything else -> ``("file", spec)``."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"weights: expected a source string, got {spec!r}")
    kind, sep, name = spec.partition(":")
    if not sep or kind not in ("torchvision", "timm"):
        return "file", spec
    if not name:
        raise ValueError(f"weights: {spec!r} names no {kind} weights")
    return ("torchvision" if kind == "torchvision" else "timm"), name


def torch_checkpoint_dir() -> Path:
    """Where torchvision caches downloaded weights: ``torch.hub.get_dir()/checkpoints``."""
    return Path(torch.hub.get_dir()) / "checkpoints"


def hf_hub_cache_dir() -> Path:
    """The Hugging Face hub cache as ``huggingface_hub`` picks it from the environment, read now
    (``HF_HUB_CACHE``, ``HUGGINGFACE_HUB_CACHE``, ``HF_HOME/hub``, ``XDG_CACHE_HOME``)."""
    home = os.environ.get("HF_HOME") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "huggingface",
    )
    legacy = os.environ.get("HUGGINGFACE_HUB_CACHE") or os.path.join(home, "hub")
    return Path(os.path.expandvars(os.path.expanduser(os.environ.get("HF_HUB_CACHE") or legacy)))


def torchvision_file(member: str, arch: str, *, download: bool = True) -> Path:
    """The cached file of torchvision's ``<arch>`` weights ``member``, downloaded into torch's
    cache when missing (and ``download``).

    Raises:
        ValueError: an unknown member; FileNotFoundError: not cached and not downloadable.
    """
    from torchvision.models import get_model_weights

    enum = get_model_weights(arch)
    try:
        weights = enum[member]
    except KeyError:
        known = [m.name for m in enum] + ["DEFAULT"]
        raise ValueError(
            f"weights: torchvision:{member} is not a {enum.__name__} member (one of {known})"
        ) from None
    url = weights.url
    folder = torch_checkpoint_dir()
    path = folder / os.path.basename(urllib.parse.urlparse(url).path)
    if path.is_file():
        return path
    why = "downloads are off"
    if download:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            match = torch.hub.HASH_REGEX.search(path.name)  # torchvision's names end in a hash
            torch.hub.download_url_to_file(url, str(path), match.group(1) if match else None)
            return path
        except (OSError, RuntimeError) as err:  # no network, refused, or a corrupt download
            why = _first_line(err)
    raise FileNotFoundError(
        f"weights: torchvision:{member} ({arch}) is not in torch's cache {folder} and could not "
        f"be downloaded ({why}): put {path.name} (from {url}) there, or pass a local file"
    )


def timm_file(name: str, *, download: bool = True) -> Path:
    """The cached state dict of timm's ``name`` (Hugging Face repo ``timm/<name>``): its
    ``model.safetensors`` (``pytorch_model.bin`` without ``safetensors``, or when the repo has no
    safetensors file), downloaded into the hub cache when missing (``download`` and not
    ``HF_HUB_OFFLINE``; needs ``huggingface_hub``).

    Raises:
        FileNotFoundError: not cached and not downloadable.
    """
    repo = f"timm/{name}"
    files = ["model.safetensors", "pytorch_model.bin"]
    if importlib.util.find_spec("safetensors") is None:
        files.reverse()  # a .bin can be read without it
    cache = hf_hub_cache_dir()
    hub = importlib.util.find_spec("huggingface_hub") is not None
    for filename in files:
        hit = _hf_cached(cache, repo, filename, hub)
        if hit is not None:
            return hit
    if not download:
        why = "downloads are off"
    elif _hf_offline():
        why = "HF_HUB_OFFLINE is set"
    elif not hub:
        why = "huggingface_hub is not installed: pip install 'egogeom[timm]'"
    else:
        got, why = _hf_download(cache, repo, files)
        if got is not None:
            return got
    raise FileNotFoundError(
        f"weights: timm:{name} is not in the Hugging Face cache {cache} and could not be "
        f"downloaded ({why}): put {files[0]} of {repo} there (its folder "
        f"models--timm--{name}, copied from an online machine's cache), or pass a local file"
    )


def _hf_cached(cache: Path, repo: str, filename: str, hub: bool) -> Path | None:
    """``repo``'s ``filename`` at revision ``main`` in the hub cache, or None."""
    if hub:
        from huggingface_hub import try_to_load_from_cache

        hit = try_to_load_from_cache(repo, filename, cache_dir=str(cache))
        return Path(hit) if isinstance(hit, str) else None
    # Without huggingface_hub: its documented cache layout, models--<org>--<name>/refs/main
    # holding the commit whose snapshots/<commit>/ folder has the files.
    folder = cache / ("models--" + repo.replace("/", "--"))
    ref = folder / "refs" / "main"
    if not ref.is_file():
        return None
    path = folder / "snapshots" / ref.read_text().strip() / filename
    return path if path.is_file() else None


def _hf_download(cache: Path, repo: str, files: list[str]) -> tuple[Path | None, str]:
    """Downloads the first of ``files`` that ``repo`` has: ``(path, "")`` or ``(None, why)``."""
    from huggingface_hub import hf_hub_download
    from huggingface_hub.utils import EntryNotFoundError, LocalEntryNotFoundError

    why = "the repository has none of " + ", ".join(files)
    for filename in files:
        try:
            return Path(hf_hub_download(repo, filename, cache_dir=str(cache))), ""
        except LocalEntryNotFoundError as err:  # the hub could not be reached
            return None, _first_line(err)
        except EntryNotFoundError:  # reached, but the repository lacks this file: the next
            continue
        except (OSError, ValueError) as err:  # unknown repository, refused, no network
            return None, _first_line(err)
    return None, why


def _hf_offline() -> bool:
    flag = os.environ.get("HF_HUB_OFFLINE") or os.environ.get("TRANSFORMERS_OFFLINE") or ""
    return flag.strip().upper() in ("1", "ON", "YES", "TRUE")


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def local_file(path: str | os.PathLike[str]) -> Path:
    """``path`` if it is a file, else a one-line :class:`FileNotFoundError`."""
    p = Path(os.fspath(path))
    if not p.is_file():
        raise FileNotFoundError(
            f"weights: no such file {os.fspath(path)!r} (expected a local state dict, "
            "torchvision:<member> or timm:<name>)"
        )
    return p


def resolve_source(spec: str, arch: str, *, download: bool = True) -> Path:
    """The local file of weights source ``spec`` for a trunk of architecture ``arch``."""
    kind, name = parse_source(spec)
    if kind == "torchvision":
        return torchvision_file(name, arch, download=download)
    if kind == "timm":
        return timm_file(name, download=download)
    return local_file(name)


def load_state_dict_file(path: str | os.PathLike[str]) -> dict[str, Tensor]:
    """Reads a state dict from a local file, as data only (no pickled code)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"weights: no such file {path!r}")
    if path.endswith(".safetensors"):
        try:
            from safetensors.torch import load_file
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError(
                f"weights: reading {path!r} needs the 'safetensors' package "
                "(pip install safetensors)"
            ) from err
        return dict(load_file(path))
    obj = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not all(isinstance(v, Tensor) for v in obj.values()):
        raise ValueError(f"weights: {path!r} does not hold a state dict of tensors")
    return obj


def _trunks(model: nn.Module) -> Iterator[tuple[str, ResNetTrunk | LightFPN, TrunkConfig]]:
    """``(module name, module, its TrunkConfig)`` of every ResNet in ``model``: each
    :class:`LightFPN` (whose source fills its inner trunk and layer4) and every other trunk."""
    inside_fpn = {id(m.trunk) for m in model.modules() if isinstance(m, LightFPN)}
    for name, m in model.named_modules():
        if isinstance(m, LightFPN):
            yield name, m, m.config.trunk
        elif isinstance(m, ResNetTrunk) and id(m) not in inside_fpn:
            yield name, m, m.config


def _is_paper_trunk(cfg: TrunkConfig) -> bool:
    return cfg.arch == "resnet50" and cfg.width == 64 and cfg.blocks in (None, (3, 4, 6))


def load_pretrained(model: nn.Module, *, download: bool = True) -> list[str]:
    """Loads every trunk's configured weights source into ``model`` (in place).

    Called once when a fresh training run starts (not on resume: the checkpoint holds the
    weights). Each file is read once, however many trunks name it. A paper-sized trunk
    (ResNet-50 at width 64) without a source gets a warning: the paper fine-tunes
    :data:`PAPER_WEIGHTS`.

    Args:
        model: any module; its :class:`ResNetTrunk`/:class:`LightFPN` submodules are loaded.
        download: fetch a named source missing from its cache (False: only what is cached).

    Returns:
        one line per loaded module: ``"<module name>: <source> (<file>)"``.
    """
    states: dict[Path, dict[str, Tensor]] = {}
    loaded = []
    for name, module, cfg in _trunks(model):
        where = name or type(model).__name__
        if cfg.weights is None:
            if _is_paper_trunk(cfg):
                warnings.warn(
                    f"training a randomly initialised ResNet-50 ({where}); the paper fine-tunes "
                    f"{PAPER_WEIGHTS}: pass --model.trunk.weights {PAPER_WEIGHTS} (or "
                    "torchvision:IMAGENET1K_V2, or a local file)",
                    UserWarning,
                    stacklevel=2,
                )
            continue
        path = resolve_source(cfg.weights, cfg.arch, download=download)
        if path not in states:
            states[path] = load_state_dict_file(path)
        module.load_state(states[path], cfg.weights)
        loaded.append(f"{where}: {cfg.weights} ({path})")
    return loaded
