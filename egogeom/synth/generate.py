"""The synthetic egocentric dataset: the driver that generates (or resumes) one in the FRAME
layout (:func:`generate_dataset`).

Its size comes from a :class:`~egogeom.synth.presets.Preset`, its actions from the plan
(:func:`~egogeom.synth.plan.plan_dataset`), each made by
:func:`~egogeom.synth.action.generate_action`.

**Determinism.** Every random stream is a :class:`numpy.random.SeedSequence` of
``(seed, tag, actor, session, action, ...)`` (:mod:`egogeom.synth.seeds`): the actor (body,
clothing, rig jitter) from ``(seed, actor)``, the room from ``(seed, actor, session)``, an
action's motion, sensor noise (per frame) and tracking from ``(seed, actor, session, action)``.
Nothing depends on the global RNGs, the worker that renders an action, or the order of the work;
torch runs single-threaded while generating so that its float reductions are reproducible. Same
seed, same bytes.

**Resumable, parallel, sharded.** :func:`generate_dataset` writes ``synth.json`` (the
configuration; a folder made with another one is refused) and each touched sequence's ``meta``
(idempotently: an existing one must be identical), then every action of the plan whose folder does
not exist yet. Actions are published atomically, so a killed run leaves complete actions and one
staging folder per interrupted action, whose finished JPEG frames are reused. ``workers > 1``
renders actions in spawned processes (each builds its own embree scenes); ``shard=(k, n)`` takes
the actions whose global plan index ``i`` has ``i % n == k``, so shards run on several machines
and merge by copying folders. One job per folder: a run holds
:func:`egogeom.io.lock.folder_lock` on its root (a second one fails at once, naming the holder's
PID), checks every argument before writing anything, reuses only staged frames that are complete
JPEGs, and on success removes the staging folders no resume needs.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io import layout
from egogeom.io.lock import folder_lock
from egogeom.io.meta import read_sequence_meta
from egogeom.io.writer import atomic_write_bytes, write_sequence_meta
from egogeom.skeleton import FRAME69
from egogeom.synth.action import generate_action
from egogeom.synth.actor_kit import actor_rig
from egogeom.synth.plan import (
    ActionSpec,
    actor_digits,
    plan_dataset,
    select_shard,
    sequence_actions,
    sequence_name,
)
from egogeom.synth.presets import Preset, get_preset
from egogeom.synth.workers import single_thread, single_threaded_children, worker_init

__all__ = [
    "MANIFEST",
    "remove_stale_staging",
    "ensure_manifest",
    "ensure_sequence_meta",
    "GenerationReport",
    "generate_dataset",
]

#: The configuration file written at the dataset root.
MANIFEST = "synth.json"
_FORMAT_VERSION = 2


def _index_tree() -> list[list[Any]]:
    return FRAME69.to_index_tree()


def ensure_sequence_meta(
    root: Path | str, preset: Preset, seed: int, actor: int, session: int
) -> None:
    """Writes the sequence's ``meta`` (intrinsics, rig transforms, skeleton) unless present.

    An existing ``meta`` (an earlier run, another shard, a concurrent worker) must hold exactly
    what this one would write, else a ValueError names the file that differs.
    """
    root = Path(root)
    seq = sequence_name(actor, session, actor_digits(preset.n_actors))
    rig = actor_rig(preset, seed, actor)
    cams = {"egocam_left": rig.camera_left, "egocam_right": rig.camera_right}
    rig_T = {"egocam_left": rig.T_device_left, "egocam_right": rig.T_device_right}
    tree = _index_tree()
    if not layout.meta_dir(root, seq).is_dir():
        try:
            write_sequence_meta(root, seq, cams, rig_T, tree)
            return
        except (FileExistsError, OSError):
            if not layout.meta_dir(root, seq).is_dir():
                raise
    meta = read_sequence_meta(root, seq)
    for v in layout.VIEWS:
        intr = meta.intrinsics[v]
        K = cams[v].K.detach().double().numpy()
        d = cams[v].d.detach().double().numpy().reshape(-1)
        size = (cams[v].width, cams[v].height)
        if not (
            intr.K is not None
            and intr.d is not None
            and np.array_equal(intr.K, K)
            and np.array_equal(intr.d, d)
            and (intr.width, intr.height) == size
        ):
            raise ValueError(
                f"{layout.intrinsics_path(root, seq, v)}: differs from this configuration's camera "
                "(another seed, preset or resolution wrote this folder)"
            )
        if not np.array_equal(
            meta.T_middle_cam[v].astype(np.float64), rig_T[v].detach().double().numpy()
        ):
            raise ValueError(
                f"{layout.transform_path(root, seq, v)}: differs from this configuration's rig"
            )
    if meta.index_tree != [list(r) for r in tree]:
        raise ValueError(f"{layout.index_tree_path(root, seq)}: differs from the FRAME-69 skeleton")


def _manifest(preset: Preset, seed: int) -> dict[str, Any]:
    return {
        "generator": "egogeom.synth",
        "format_version": _FORMAT_VERSION,
        "seed": int(seed),
        "fps": preset.fps,
        "preset": preset.to_dict(),
    }


def ensure_manifest(root: Path | str, preset: Preset, seed: int) -> None:
    """Writes ``root/synth.json`` or checks that the one there has this configuration."""
    path = Path(root) / MANIFEST
    want = _manifest(preset, seed)
    if path.is_file():
        try:
            have = json.loads(path.read_text(encoding="utf-8"))
        except ValueError as err:
            raise ValueError(f"{path}: not a JSON file ({err})") from err
        if have != want:
            raise ValueError(
                f"{path}: this folder was generated with another configuration "
                f"(seed {have.get('seed')!r}, preset {have.get('preset')!r}); "
                "use another --out or the same options"
            )
        return
    atomic_write_bytes(path, (json.dumps(want, indent=1, sort_keys=True) + "\n").encode())


@dataclasses.dataclass
class GenerationReport:
    """What :func:`generate_dataset` did: actions of the shard, done before (skipped), rendered
    now, frames rendered, wall seconds and per-action (sequence/name -> seconds, frames)."""

    root: Path
    n_planned: int
    n_skipped: int
    n_generated: int
    frames: int
    seconds: float
    per_action: dict[str, tuple[float, int]] = dataclasses.field(default_factory=dict)

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


def _task(
    args: tuple[str, Preset, int, tuple[ActionSpec, ...], tuple[ActionSpec, ...]],
) -> list[tuple[str, float, int]]:
    """Writes the sequence's meta, then renders actions of the sequence in a row (one worker
    keeps the actor's kit, the room and the sequence's motions cached across them)."""
    root, preset, seed, specs, seq_specs = args
    ensure_sequence_meta(root, preset, seed, specs[0].actor, specs[0].session)
    out = []
    for spec in specs:
        t0 = time.perf_counter()
        n = generate_action(root, preset, seed, spec, seq_specs)
        out.append((f"{spec.sequence}/{spec.name}", time.perf_counter() - t0, n))
    return out


def generate_dataset(
    root: Path | str,
    preset: str | Preset = "tiny",
    seed: int = 0,
    *,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    **overrides: Any,
) -> GenerationReport:
    """Generates (or resumes) a synthetic dataset in the FRAME layout under ``root``.

    Args:
        preset: a :data:`~egogeom.synth.presets.PRESETS` name or a
            :class:`~egogeom.synth.presets.Preset`; ``overrides`` replace its fields (e.g.
            ``resolution=96``, ``frames=20``, ``n_actors=2``).
        seed: the dataset seed (every random stream derives from it).
        workers: processes rendering actions in parallel (spawned; 1 = this process).
        shard: ``(k, n)``: generate only the actions with plan index ``i % n == k``.
        progress: a tqdm bar over actions with the frame rate.
    """
    cfg = get_preset(preset, **overrides)
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    # every argument is checked before anything is written (a refused seed leaves no manifest)
    plan = plan_dataset(cfg, seed)
    mine = select_shard(plan, shard)
    if isinstance(root, str) and not root.strip():  # Path("") would be the current folder
        raise ValueError("root: expected a folder path, got an empty string")
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise ValueError(f"root: {root} exists and is not a folder")
    root.mkdir(parents=True, exist_ok=True)
    with folder_lock(root, "egogeom synth"):
        return _generate_locked(root, cfg, seed, plan, mine, workers, progress)


def _generate_locked(
    root: Path,
    cfg: Preset,
    seed: int,
    plan: list[ActionSpec],
    mine: list[ActionSpec],
    workers: int,
    progress: bool,
) -> GenerationReport:
    ensure_manifest(root, cfg, seed)
    todo = [s for s in mine if not layout.action_dir(root, s.sequence, s.name).is_dir()]
    # the metas of sequences with actions to render are written (or checked) by their tasks,
    # in the workers; a complete sequence's meta is checked here
    pending = {(s.actor, s.session) for s in todo}
    for actor, session in dict.fromkeys((s.actor, s.session) for s in mine):
        if (actor, session) not in pending:
            ensure_sequence_meta(root, cfg, seed, actor, session)
    report = GenerationReport(root, len(mine), len(mine) - len(todo), 0, 0, 0.0)
    # one task per sequence (its actions in plan order), the longest first
    groups: dict[tuple[int, int], list[ActionSpec]] = {}
    for s in todo:
        groups.setdefault((s.actor, s.session), []).append(s)
    tasks = [
        (str(root), cfg, int(seed), tuple(g), sequence_actions(plan, g[0]))
        for g in sorted(groups.values(), key=lambda g: (-sum(s.n_frames for s in g), g[0].index))
    ]
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="action", desc=f"synth {cfg.name}", dynamic_ncols=True)
    t0 = time.perf_counter()

    def record(results: list[tuple[str, float, int]]) -> None:
        for key, dt, n in results:
            report.per_action[key] = (dt, n)
            report.n_generated += 1
            report.frames += n
            if bar is not None:
                el = time.perf_counter() - t0
                bar.set_postfix(frames=report.frames, fps=f"{report.frames / max(el, 1e-9):.1f}")
                bar.update(1)

    try:
        if workers == 1 or len(tasks) <= 1:
            with single_thread():
                for task in tasks:
                    record(_task(task))
        else:
            ctx = mp.get_context("spawn")
            with single_threaded_children():
                pool = ctx.Pool(min(workers, len(tasks)), initializer=worker_init)
            with pool:
                for result in pool.imap_unordered(_task, tasks, chunksize=1):
                    record(result)
    finally:
        if bar is not None:
            bar.close()
    report.seconds = time.perf_counter() - t0
    remove_stale_staging(root)
    return report


def remove_stale_staging(root: Path) -> list[Path]:
    """Removes the staging folders that no resume needs: ``actions/.<a>.partial`` of actions
    that are complete, and ``.meta.partial-*`` left by an interrupted meta write (the meta is
    written in one piece, never resumed). Staging of unfinished actions is kept. Returns the
    folders removed."""
    removed = []
    for seq in sorted(p for p in root.iterdir() if p.is_dir() and not layout.is_hidden(p.name)):
        stale = list(seq.glob(".meta.partial-*"))
        acts = seq / "actions"
        if acts.is_dir():
            stale += [
                p for p in acts.glob(".*.partial") if (acts / p.name[1 : -len(".partial")]).is_dir()
            ]
        for p in stale:
            shutil.rmtree(p)
            removed.append(p)
    return removed
