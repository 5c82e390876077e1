"""One action of the synthetic dataset, from its plan entry to its folder in the FRAME layout.

1. motion (:func:`action_motion`: :func:`~egogeom.synth.motion.make_motion` for the sequence's
   actor, redrawn while a headset camera would enter the body);
2. kinematics and headset (:func:`action_arrays`: link poses, FRAME-69 joints, the GT poses of
   M (``egocam_middle``), L and R from :class:`~egogeom.synth.rig.HeadsetRig`, the headset's own
   tracking, projections);
3. per frame the body's solids and the sequence's room (:func:`sequence_room`) ray-cast from the
   egogeom cameras' own rays (:class:`~egogeom.synth.render.ShapeRenderer`) under the action's
   lighting (:func:`action_lighting`), and each joint's visibility by ray test
   (:func:`action_masks`);
4. everything written by :class:`egogeom.io.ActionWriter`, atomically (:func:`generate_action`).

Stored arrays are float32; ``joints3D_cc`` and ``joints2D`` are computed in float64 *from the
rounded stored* joints and poses, so ``egogeom check`` recomputes them to ~1e-5 px. ``masks`` is
the ray-test visibility; the 40 finger joints (the humanoid has no fingers: they sit at the
wrist) are never marked visible. The renderer, the room and the visibility test need trimesh and
embree, imported where they are first used.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom.io import layout
from egogeom.io.writer import ActionWriter
from egogeom.synth.actor_kit import ActorKit, actor_kit
from egogeom.synth.motion import make_motion
from egogeom.synth.plan import ActionSpec
from egogeom.synth.presets import Preset
from egogeom.synth.seeds import Stream, stream_rng
from egogeom.synth.signals import smooth_noise
from egogeom.synth.tracking import track_poses
from egogeom.synth.workers import single_thread

__all__ = [
    "camera_clearance",
    "motion_draw",
    "action_motion",
    "sequence_room",
    "action_arrays",
    "action_lighting",
    "action_masks",
    "generate_action",
]

_MAX_ATTEMPTS = 16
_HEAD_MOTION_ATTEMPTS = 12  # the last draws keep the clip's own neck motion (no added head motion)


def camera_clearance(
    kit: ActorKit, T_world_link: torch.Tensor, poses: dict[str, torch.Tensor]
) -> torch.Tensor:
    """(T,) least signed distance (m) of the three camera centres (L, R, M) to the posed body."""
    centres = torch.stack(
        [poses[c][:, :3, 3] for c in ("left", "right", "middle")], dim=1
    )  # (T, 3, 3)
    return kit.signed_distance(centres, T_world_link).min(dim=-1).values


def _camera_points(kit: ActorKit) -> torch.Tensor:
    """(3, 3) centres of L, R and M in the head frame."""
    rig = kit.rig
    return torch.stack(
        [rig.T_head_left[:3, 3], rig.T_head_right[:3, 3], rig.T_head_device[:3, 3]]
    ).double()


def _motion(
    preset: Preset, seed: int, spec: ActionSpec, kit: ActorKit
) -> tuple[Any, int, float, torch.Tensor]:
    """The first draw whose cameras stay ``min_clearance`` outside the body in every frame.

    With a head-mounted rig, strong head pitch/yaw can swing the headset into the shoulders
    (dance, crawl, kick clips): such draws are redrawn; the last draws add no head motion. If no
    draw keeps the clearance, the one with the largest clearance is used, provided the cameras
    stay outside the body; else a RuntimeError names the action. Returns the motion, the draw,
    its clearance and its (T, L, 4, 4) link transforms (reused by the action's arrays and room).
    """
    seconds = (spec.n_frames - 1) / preset.fps
    best: tuple[Any, int, float, torch.Tensor] | None = None
    for attempt in range(_MAX_ATTEMPTS):
        rng = stream_rng(seed, Stream.MOTION, spec.actor, spec.session, spec.slot, attempt)
        m = make_motion(
            rng,
            kit.actor,
            list(spec.clips),
            seconds,
            fps=preset.fps,
            fk=kit.fk,
            head_motion=attempt < _HEAD_MOTION_ATTEMPTS,
            dtype=torch.float64,
            camera_clearance=preset.min_clearance + 0.005,
            camera_points=_camera_points(kit),
            upper=spec.upper,
            perturb_deg=preset.perturb_deg,
            turn_deg=preset.turn_deg,
        )
        if m.n_frames != spec.n_frames:  # pragma: no cover - make_motion cuts to the length asked
            raise RuntimeError(
                f"{spec.sequence}/{spec.name}: {m.n_frames} motion frames, expected {spec.n_frames}"
            )
        T = kit.fk.link_transforms(m)
        poses = kit.rig.poses(kit.fk.head(m, T).T_world_head)
        clearance = float(camera_clearance(kit, T, poses).min())
        if clearance >= preset.min_clearance:
            return m, attempt, clearance, T
        if best is None or clearance > best[2]:
            best = (m, attempt, clearance, T)
    assert best is not None
    if best[2] > 0.0:
        return best
    raise RuntimeError(
        f"{spec.sequence}/{spec.name}: in all {_MAX_ATTEMPTS} motion draws a camera enters "
        f"the body (best clearance {best[2]:.3f} m)"
    )


@functools.lru_cache(maxsize=64)
def _motion_cached(
    preset: Preset, seed: int, spec: ActionSpec
) -> tuple[Any, int, float, torch.Tensor]:
    return _motion(preset, seed, spec, actor_kit(preset, seed, spec.actor))


def motion_draw(preset: Preset, seed: int, spec: ActionSpec) -> tuple[int, float]:
    """Which draw :func:`action_motion` kept for ``spec`` and its camera clearance (m)."""
    _, attempt, clearance, _ = _motion_cached(preset, seed, spec)
    return attempt, clearance


def action_motion(preset: Preset, seed: int, spec: ActionSpec) -> Any:
    """The action's :class:`~egogeom.synth.motion.Motion` (float64, ``spec.n_frames`` frames).

    Drawn from the action's stream; a draw in which a camera comes closer than
    ``preset.min_clearance`` to the body (the headset in a shoulder) is replaced by the next
    (see :func:`motion_draw`).
    """
    return _motion_cached(preset, seed, spec)[0]


@functools.lru_cache(maxsize=8)
def _room(preset: Preset, seed: int, specs: tuple[ActionSpec, ...]) -> Any:
    from egogeom.synth.scene import make_room  # trimesh: loaded when a room is built

    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for spec in specs:
        kit = actor_kit(preset, seed, spec.actor)
        motion, _, _, T_link = _motion_cached(preset, seed, spec)
        joints, _ = kit.fk.joints(motion, T_link)
        xz = joints[..., [0, 2]].reshape(-1, 2).numpy()
        lo, hi = np.minimum(lo, xz.min(0)), np.maximum(hi, xz.max(0))
    # 40 cm around everything the bodies reach, rounded outward to 1 cm (robust to float noise)
    lo = np.floor((lo - 0.4) * 100.0) / 100.0
    hi = np.ceil((hi + 0.4) * 100.0) / 100.0
    s = specs[0]
    room_seed = int(stream_rng(seed, Stream.ROOM, s.actor, s.session).integers(2**62))
    area = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    return make_room(room_seed, area, n_furniture=preset.furniture)


def sequence_room(preset: Preset, seed: int, specs: Sequence[ActionSpec]) -> Any:
    """The sequence's :class:`~egogeom.synth.scene.Room`, built around all its actions' motions.

    ``specs``: every action of the sequence (from :func:`~egogeom.synth.plan.plan_dataset`), so that
    the room is the same whichever of them is rendered, by whichever process.
    """
    specs = tuple(sorted(specs, key=lambda s: s.index))
    if len({(s.actor, s.session) for s in specs}) != 1:
        raise ValueError("sequence_room: specs must all belong to one sequence")
    return _room(preset, seed, specs)


def _project(camera: Any, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of camera-frame points (-1 where the model cannot project them) and whether the
    model projects them validly."""
    uv_t, valid = camera.project(torch.from_numpy(points_cam))
    uv = uv_t.numpy()
    ok = valid.numpy() & np.isfinite(uv).all(-1)
    return np.where(np.isfinite(uv), uv, -1.0), ok


def action_arrays(
    preset: Preset,
    seed: int,
    spec: ActionSpec,
    motion: Any,
    kit: ActorKit,
    T_world_link: torch.Tensor | None = None,
) -> dict[str, Any]:
    """Everything of an action except visibility, as stored (float32) plus float64 work copies.

    Returns a dict with ``joints_3d`` (T, 69, 3), ``poses`` / ``on_device_poses`` (cam -> (T, 4,
    4)), ``joints_cam`` / ``joints_2d`` (view -> (T, 69, 3) / (T, 69, 2)), all float32,
    ``in_view`` (view -> (T, 69) bool: validly projected into the image, within the lens's
    ``max_angle``) and ``T_world_link`` (T, L, 4, 4) float64 for posing the body.
    ``T_world_link``: the motion's link transforms if already computed (``kit.fk.link_transforms
    (motion)``, as :func:`action_motion`'s draw has them), else computed here.
    """
    fk, rig = kit.fk, kit.rig
    T_link = fk.link_transforms(motion) if T_world_link is None else T_world_link
    joints, _ = fk.joints(motion, T_link)
    gt = rig.poses(fk.head(motion, T_link).T_world_head)
    tracked_mid = track_poses(
        gt["middle"],
        preset.fps,
        stream_rng(seed, Stream.TRACK, spec.actor, spec.session, spec.slot),
    )
    extr = {"left": rig.T_device_left, "right": rig.T_device_right}
    poses = {"egocam_middle": gt["middle"], **{f"egocam_{v}": gt["middle"] @ extr[v] for v in extr}}
    on_device = {
        "egocam_middle": tracked_mid,
        **{f"egocam_{v}": tracked_mid @ extr[v] for v in extr},
    }
    f32 = lambda t: t.detach().to(torch.float32).cpu().numpy()  # noqa: E731
    out: dict[str, Any] = {
        "joints_3d": f32(joints),
        "poses": {k: f32(v) for k, v in poses.items()},
        "on_device_poses": {k: f32(v) for k, v in on_device.items()},
        "joints_cam": {},
        "joints_2d": {},
        "T_world_link": T_link,
    }
    j64 = out["joints_3d"].astype(np.float64)
    out["in_view"] = {}
    for v, cam in (("egocam_left", rig.camera_left), ("egocam_right", rig.camera_right)):
        T = out["poses"][v].astype(np.float64)
        pc = np.einsum("nji,nkj->nki", T[:, :3, :3], j64 - T[:, None, :3, 3])  # R^T (p - t)
        out["joints_cam"][v] = pc.astype(np.float32)
        uv, valid = _project(cam, pc)
        out["joints_2d"][v] = uv.astype(np.float32)
        # in view: validly projected, inside the image, within the lens's field of view
        inside = cam.in_image(torch.from_numpy(uv)).numpy()
        cos = pc[..., 2] / np.maximum(np.linalg.norm(pc, axis=-1), 1e-12)
        out["in_view"][v] = valid & inside & (cos >= math.cos(rig.max_angle) - 1e-12)
    return out


@functools.lru_cache(maxsize=4)
def _renderer(preset: Preset, seed: int, specs: tuple[ActionSpec, ...]) -> Any:
    from egogeom.synth.render import ShapeRenderer

    return ShapeRenderer(_room(preset, seed, specs))


def action_lighting(preset: Preset, seed: int, spec: ActionSpec, room: Any) -> list[Any]:
    """Per frame :class:`~egogeom.synth.render.Lighting` of an action: the room's light with a
    smooth drift of its intensity (``light_jitter``), the exposure (``exposure_jitter``: an
    offset per action plus a smooth drift) and the white balance (``white_balance``: red and
    blue gains per action plus a small drift). From the action's own stream: independent of the
    pose, the worker and the frame a resumed run starts at."""
    from egogeom.synth.render import Lighting

    rng = stream_rng(seed, Stream.LIGHT, spec.actor, spec.session, spec.slot)
    n = spec.n_frames
    drift = smooth_noise(rng, n, preset.fps, 1.5, dims=4).numpy()  # (n, 4)
    exposure0 = rng.normal(0.0, preset.exposure_jitter)
    wb0 = rng.normal(0.0, preset.white_balance, size=2)
    out = []
    for t in range(n):
        log_i = preset.light_jitter * drift[t, 0]
        log_e = exposure0 + 0.5 * preset.exposure_jitter * drift[t, 1]
        wb = wb0 + 0.25 * preset.white_balance * drift[t, 2:4]
        gain = math.exp(log_e) * np.exp(np.array([wb[0], 0.0, wb[1]]))
        out.append(
            Lighting(
                position=room.light,
                colour=np.asarray(room.light_colour) * room.light_intensity * math.exp(log_i),
                ambient=np.asarray(room.ambient_colour) * room.ambient,
                gain=gain,
                falloff=room.falloff,
            )
        )
    return out


def generate_action(
    root: Path | str,
    preset: Preset,
    seed: int,
    spec: ActionSpec,
    sequence_specs: Sequence[ActionSpec],
) -> int:
    """Renders and writes one action (resuming its staged frames); returns the frames rendered.

    ``sequence_specs``: every action of ``spec``'s sequence (the room is built around them all).
    An action whose folder exists is left alone (0 frames).
    """
    root = Path(root)
    if layout.action_dir(root, spec.sequence, spec.name).is_dir():
        return 0
    with single_thread():  # reproducible torch reductions (FK, projections) in any process
        return _generate_action(root, preset, seed, spec, sequence_specs)


def action_masks(arrays: dict[str, Any], kit: ActorKit, renderer: Any) -> dict[str, np.ndarray]:
    """Per view (T, 69) visibility of the action's joints (see
    :func:`~egogeom.synth.visibility.shapes_visibility`); fingers are never visible."""
    from egogeom.synth.visibility import shapes_visibility

    posed = kit.shapes.posed(arrays["T_world_link"].numpy())
    joints = arrays["joints_3d"].astype(np.float64)
    masks = {}
    for v in layout.VIEWS:
        centres = arrays["poses"][v][:, :3, 3].astype(np.float64)
        vis = shapes_visibility(
            joints,
            centres,
            arrays["in_view"][v] & kit.filled[None],
            posed,
            renderer.scene,
            kit.own_links,
            kit.joint_radius,
        )
        masks[v] = vis & kit.filled[None]
    return masks


def _generate_action(
    root: Path, preset: Preset, seed: int, spec: ActionSpec, sequence_specs: Sequence[ActionSpec]
) -> int:
    kit = actor_kit(preset, seed, spec.actor)
    specs = tuple(sorted(sequence_specs, key=lambda s: s.index))
    renderer = _renderer(preset, seed, specs)
    motion, _, _, T_world_link = _motion_cached(preset, seed, spec)
    arrays = action_arrays(preset, seed, spec, motion, kit, T_world_link)
    writer = ActionWriter(root, spec.sequence, spec.name, jpeg_quality=preset.jpeg_quality)
    start = writer.frames_written()
    n = spec.n_frames
    masks = action_masks(arrays, kit, renderer)
    lighting = action_lighting(preset, seed, spec, renderer.room)
    T_link = arrays["T_world_link"].numpy()
    poses64 = {v: arrays["poses"][v].astype(np.float64) for v in layout.VIEWS}
    views = {v: (kit.rays[v.split("_")[1]], kit.head_hits[v.split("_")[1]]) for v in layout.VIEWS}
    rendered = 0
    for t in range(start, n):  # frames before `start` were staged by an interrupted run
        noise = stream_rng(seed, Stream.NOISE, spec.actor, spec.session, spec.slot, t)
        images = renderer.render(
            kit.shapes.posed(T_link[t]),
            kit.albedo,
            [(poses64[v][t], *views[v]) for v in layout.VIEWS],
            lighting[t],
            vignetting=preset.vignetting,
            noise_std=preset.noise_std,
            rng=noise,
            rigid=kit.rigid,
        )
        writer.write_frames(t, [images])
        rendered += 1
    writer.finish(
        joints_3d=arrays["joints_3d"],
        joints_2d=arrays["joints_2d"],
        joints_cam=arrays["joints_cam"],
        masks=masks,
        poses=arrays["poses"],
        on_device_poses=arrays["on_device_poses"],
        require_images=True,
    )
    return rendered
