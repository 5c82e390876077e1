"""Synthetic data generation speed: whole datasets (frames/s) and the per-frame stages.

1. **Dataset**: ``generate_dataset`` on a dataset of many short actions (default 8 actors x 1
   session x 2 actions x 60-110 frames, 96 px, 2 workers), wall-clock frames/s from start to
   end (spawning the workers, every actor's setup, motions, rooms, rendering, JPEG, npz), and
   the CPU seconds of all processes.
2. **Stages** (one process, one action): per-actor setup, the motion draw, per-action arrays
   and visibility, then per stereo frame the renderer (analytic body solids in the static room's
   embree scene, both views; its reference arithmetic, ``reference=True``, on the same frames,
   interleaved) and the JPEG encoding; next to it, on the same frames, the
   tessellated-mesh renderer the generator used before (a new embree scene with the posed
   ~6k-face body per frame, each view rendered on its own, visibility by repeated ray casts per
   frame and view).
3. **Per action** (one process, ``--per-action`` short actions of one actor, ``--action-frames``
   long like the demo's): mean ms of the motion draw, the arrays and the visibility, each next
   to the path without the caches of issue 27 (every clip resampled per draw, the link
   transforms recomputed for the arrays), and the per-actor kit of a second actor (imports warm).

    python benchmarks/bench_synth.py [--actors 8] [--actions 2] [--frames 60:110]
        [--resolution 96] [--workers 2] [--per-action 12] [--action-frames 7:9]
        [--no-dataset] [--no-stages] [--no-actions]
"""

from __future__ import annotations

import argparse
import io
import os
import resource
import tempfile
import time

import numpy as np
import torch


def _frames(text: str) -> tuple[int, int]:
    lo, _, hi = text.partition(":")
    return int(lo), int(hi or lo)


def bench_dataset(args: argparse.Namespace) -> None:
    from egogeom.synth.generate import generate_dataset

    cfg = dict(
        n_actors=args.actors,
        sessions=1,
        actions=args.actions,
        frames=_frames(args.frames),
        resolution=args.resolution,
    )
    with tempfile.TemporaryDirectory() as tmp:
        c0 = time.process_time()
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        rep = generate_dataset(
            f"{tmp}/d", "tiny", args.seed, workers=args.workers, progress=False, **cfg
        )
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = time.process_time() - c0 + (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    print(
        f"dataset: {args.actors} actors x {args.actions} actions x {args.frames} frames at "
        f"{args.resolution} px, {args.workers} workers: {rep.frames} stereo frames in "
        f"{rep.seconds:.1f} s = {rep.frames_per_second:.1f} frames/s "
        f"({cpu:.0f} CPU-s, {rep.frames / max(cpu, 1e-9):.1f} frames per CPU-second)"
    )


def bench_stages(args: argparse.Namespace) -> None:
    from PIL import Image

    from egogeom.io import layout
    from egogeom.synth.action import (
        _renderer,
        action_arrays,
        action_lighting,
        action_masks,
        action_motion,
    )
    from egogeom.synth.actor_kit import actor_kit
    from egogeom.synth.plan import plan_dataset, sequence_actions
    from egogeom.synth.presets import get_preset
    from egogeom.synth.render import Renderer
    from egogeom.synth.visibility import joint_visibility

    torch.set_num_threads(1)
    preset = get_preset(
        "tiny", n_actors=2, sessions=1, actions=2, frames=(90, 90), resolution=args.resolution
    )
    plan = plan_dataset(preset, args.seed)
    spec = plan[0]
    t0 = time.perf_counter()
    kit = actor_kit(preset, args.seed, spec.actor)
    t_kit = time.perf_counter() - t0
    t0 = time.perf_counter()
    motion = action_motion(preset, args.seed, spec)
    t_motion = time.perf_counter() - t0
    t0 = time.perf_counter()
    ren = _renderer(preset, args.seed, sequence_actions(plan, spec))
    t_room = time.perf_counter() - t0 - 0.0
    t0 = time.perf_counter()
    arrays = action_arrays(preset, args.seed, spec, motion, kit)
    t_arrays = time.perf_counter() - t0
    t0 = time.perf_counter()
    action_masks(arrays, kit, ren)
    t_masks = time.perf_counter() - t0
    light = action_lighting(preset, args.seed, spec, ren.room)
    T_link = arrays["T_world_link"].numpy()
    poses = {v: arrays["poses"][v].astype(np.float64) for v in layout.VIEWS}
    n = spec.n_frames

    # the renderer, and next to it frame by frame its reference arithmetic (reference=True)
    images = []
    spent = {False: 0.0, True: 0.0}
    for t in range(n):
        views = [
            (poses[v][t], kit.rays[v.split("_")[1]], kit.head_hits[v.split("_")[1]])
            for v in layout.VIEWS
        ]
        for reference in (True, False) if t % 2 else (False, True):
            t0 = time.perf_counter()
            out = ren.render(
                kit.shapes.posed(T_link[t]),
                kit.albedo,
                views,
                light[t],
                vignetting=preset.vignetting,
                noise_std=preset.noise_std,
                rng=np.random.default_rng(t),
                rigid=kit.rigid,
                reference=reference,
            )
            spent[reference] += time.perf_counter() - t0
        images.append(out)
    t_render, t_reference = spent[False] / n, spent[True] / n
    t0 = time.perf_counter()
    for pair in images:
        for im in pair:
            Image.fromarray(im).save(io.BytesIO(), format="JPEG", quality=preset.jpeg_quality)
    t_jpeg = (time.perf_counter() - t0) / n

    # the tessellated mesh, rebuilt into embree per frame (the previous renderer)
    old = Renderer(ren.room)
    body = kit.body
    joints = torch.from_numpy(arrays["joints_3d"].astype(np.float64))
    cams = {"egocam_left": kit.rig.camera_left, "egocam_right": kit.rig.camera_right}
    m = min(n, 30)
    t0 = time.perf_counter()
    for t in range(m):
        scene = old.prepare(body.posed(T_link[t]), body.face_colour)
        for v in layout.VIEWS:
            T = torch.from_numpy(poses[v][t])
            joint_visibility(
                joints[t],
                T,
                cams[v],
                scene.rays,
                body.face_link,
                kit.own_links,
                kit.joint_radius,
                kit.rig.max_angle,
            )
            old.render(
                scene,
                T,
                kit.rays[v.split("_")[1]],
                vignetting=preset.vignetting,
                noise_std=preset.noise_std,
                rng=np.random.default_rng(t),
            )
    t_mesh = (time.perf_counter() - t0) / m
    print(f"stages ({args.resolution} px, one process, ms):")
    print(f"  per actor   kit (FK, solids, rays, head hits)   {1e3 * t_kit:8.1f}")
    print(f"  per action  motion draw(s)                      {1e3 * t_motion:8.1f}")
    print(f"  per seq.    room (+ the sequence's motions)     {1e3 * t_room:8.1f}")
    print(f"  per action  arrays (FK, poses, projections)     {1e3 * t_arrays:8.1f}")
    print(f"  per action  visibility (all frames, both views) {1e3 * t_masks:8.1f}")
    print(f"  per frame   render both views                   {1e3 * t_render:8.1f}")
    print(f"  per frame   render both views, reference        {1e3 * t_reference:8.1f}")
    print(f"  renderer: reference / new {t_reference / t_render:.2f}x")
    print(f"  per frame   JPEG both views                     {1e3 * t_jpeg:8.1f}")
    print(f"  per frame   mesh renderer + visibility (before) {1e3 * t_mesh:8.1f}")
    print(f"  render speed-up per frame: {t_mesh / t_render:.2f}x")
    print("  load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


def bench_actions(args: argparse.Namespace) -> None:
    import egogeom.synth.action as act
    from egogeom.synth.actor_kit import actor_kit
    from egogeom.synth.clips import _resampled_clip
    from egogeom.synth.plan import plan_dataset, sequence_actions
    from egogeom.synth.presets import get_preset

    torch.set_num_threads(1)
    preset = get_preset(
        "tiny",
        n_actors=2,
        sessions=1,
        actions=args.per_action,
        frames=_frames(args.action_frames),
        resolution=args.resolution,
    )
    plan = plan_dataset(preset, args.seed)
    first, second = (sorted({s.actor for s in plan}) + [None])[:2]
    actor_kit(preset, args.seed, first)  # the imports and the compiled camera kernels
    t0 = time.perf_counter()
    if second is not None:
        actor_kit(preset, args.seed, second)
    t_kit = time.perf_counter() - t0
    specs = [s for s in plan if s.actor == first]
    kit = actor_kit(preset, args.seed, first)
    ren = act._renderer(preset, args.seed, sequence_actions(plan, specs[0]))
    t = dict.fromkeys(("motion_old", "motion", "arrays_old", "arrays", "masks"), 0.0)
    for spec in specs:
        _resampled_clip.cache_clear()  # the old path: each draw resamples its clips
        t0 = time.perf_counter()
        act._motion(preset, args.seed, spec, kit)
        t["motion_old"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        motion, _, _, T_link = act._motion(preset, args.seed, spec, kit)
        t["motion"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        act.action_arrays(preset, args.seed, spec, motion, kit)
        t["arrays_old"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        arrays = act.action_arrays(preset, args.seed, spec, motion, kit, T_link)
        t["arrays"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        act.action_masks(arrays, kit, ren)
        t["masks"] += time.perf_counter() - t0
    ms = {k: 1e3 * v / len(specs) for k, v in t.items()}
    old = ms["motion_old"] + ms["arrays_old"] + ms["masks"]
    new = ms["motion"] + ms["arrays"] + ms["masks"]
    print(f"per action ({len(specs)} actions of {args.action_frames} frames, one process, ms):")
    print(f"  per actor   kit, second actor                   {1e3 * t_kit:8.1f}")
    print(f"  motion draw        {ms['motion']:8.1f}   (uncached clips {ms['motion_old']:8.1f})")
    print(f"  arrays             {ms['arrays']:8.1f}   (FK recomputed  {ms['arrays_old']:8.1f})")
    print(f"  visibility         {ms['masks']:8.1f}")
    print(f"  per action total   {new:8.1f}   (before         {old:8.1f}): {old / new:.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--actors", type=int, default=8, help="dataset: actors")
    ap.add_argument("--actions", type=int, default=2, help="dataset: actions per session")
    ap.add_argument("--frames", default="60:110", help="dataset: frames per action, lo:hi")
    ap.add_argument("--resolution", type=int, default=96, help="image size (px)")
    ap.add_argument("--workers", type=int, default=2, help="dataset: processes")
    ap.add_argument("--seed", type=int, default=1, help="dataset seed")
    ap.add_argument(
        "--per-action", type=int, default=12, help="per action: how many short actions of one actor"
    )
    ap.add_argument("--action-frames", default="7:9", help="per action: their frames, lo:hi")
    ap.add_argument("--no-dataset", action="store_true", help="skip the dataset")
    ap.add_argument("--no-stages", action="store_true", help="skip the stages")
    ap.add_argument("--no-actions", action="store_true", help="skip the per-action timings")
    args = ap.parse_args()
    if not args.no_stages:
        bench_stages(args)
    if not args.no_actions:
        bench_actions(args)
    if not args.no_dataset:
        bench_dataset(args)


if __name__ == "__main__":
    main()
