"""The synthetic dataset generator end to end (``egogeom synth``) on a reduced ``tiny`` preset.

One dataset (2 actors x 1 session x 2 actions x 16 frames at 48 px) is generated once per test
session; the acceptance checks of issue 4 run on it: ``egogeom check``, projection vs an OpenCV
reference, visibility vs an independent ray test, physical plausibility, determinism across
processes and worker counts, resume after SIGKILL, shards merging into the unsharded dataset.
"""

from __future__ import annotations

import filecmp
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from egogeom.io import (
    check_dataset,
    layout,
    list_actions,
    list_sequences,
    read_action,
    read_sequence_meta,
)
from egogeom.io.lock import FolderInUseError, folder_lock
from egogeom.skeleton import FRAME69
from egogeom.synth.action import (
    action_arrays,
    action_motion,
    camera_clearance,
    motion_draw,
    sequence_room,
)
from egogeom.synth.actor_kit import ActorKit, actor_kit
from egogeom.synth.generate import MANIFEST, ensure_sequence_meta, generate_dataset
from egogeom.synth.plan import plan_dataset
from egogeom.synth.presets import Preset, get_preset

CFG = {"n_actors": 2, "sessions": 1, "actions": 2, "frames": 16, "resolution": 48}
CLI_CFG = [
    "--preset",
    "tiny",
    "--actors",
    "2",
    "--sessions",
    "1",
    "--actions",
    "2",
    "--frames",
    "16",
    "--resolution",
    "48",
]
SEED = 7
REPO = Path(__file__).resolve().parents[1]


def _preset() -> Preset:
    return get_preset("tiny", **CFG)


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth") / "tiny"
    report = generate_dataset(root, "tiny", SEED, progress=False, **CFG)
    assert report.n_generated == 4 and report.frames == 4 * 16
    return root


def _files(root: Path) -> dict[str, Path]:
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("*")) if p.is_file()}


def _assert_same_tree(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    different = [k for k in fa if not filecmp.cmp(fa[k], fb[k], shallow=False)]
    assert not different, f"{len(different)} files differ, e.g. {different[:3]}"


def _run_cli(out: Path, *extra: str, **popen) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [
        sys.executable,
        "-m",
        "egogeom.cli",
        "synth",
        "--out",
        str(out),
        "--seed",
        str(SEED),
        "--no-progress",
        *CLI_CFG,
        *extra,
    ]
    return subprocess.Popen(
        cmd, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, **popen
    )


# ----------------------------------------------------------------------------------- acceptance
def test_dataset_passes_check(dataset):
    report = check_dataset(dataset)
    assert report.ok, [str(p) for p in report.problems]
    assert len(report.actions) == 4
    assert all(st.n_frames == 16 and st.max_px_error < 1e-3 for st in report.actions)
    assert sum(st.n_visible for st in report.actions) > 100
    assert list_sequences(dataset) == ["actor00_seq1", "actor01_seq1"]
    assert json.loads((dataset / MANIFEST).read_text())["seed"] == SEED


def test_layout_files_and_dtypes(dataset):
    seq = "actor00_seq1"
    action = list_actions(dataset, seq)[0]
    folder = layout.action_dir(dataset, seq, action)
    for cam in (*layout.VIEWS, layout.MIDDLE):
        assert layout.pose_path(folder, cam).is_file()
        assert layout.on_device_pose_path(folder, cam).is_file()
    a = read_action(dataset, seq, action)
    assert a.joints_3d.shape == (16, 69, 3) and a.joints_3d.dtype == np.float32
    meta = read_sequence_meta(dataset, seq)
    assert meta.joint_names == FRAME69.names
    assert (meta.intrinsics["egocam_left"].width, meta.intrinsics["egocam_left"].height) == (48, 48)
    # fingers (not modelled) are never visible; the 15 Mo2Cap2 joints are
    fingers = [
        i
        for i, n in enumerate(FRAME69.names)
        if any(f in n for f in ("Thumb", "Index", "Middle", "Ring", "Pinky"))
    ]
    assert len(fingers) == 40
    for v in layout.VIEWS:
        assert not a.masks[v][:, fingers].any()
    # tracking differs from ground truth, by SLAM-like amounts (mm to cm), and is rigid
    gap = np.linalg.norm(
        a.on_device_poses[layout.MIDDLE][:, :3, 3] - a.poses[layout.MIDDLE][:, :3, 3], axis=-1
    )
    assert 1e-5 < gap.max() < 0.1


def test_projection_matches_opencv(dataset):
    """joints2D = projection of joints_3D through the stored GT pose and intrinsics (cv2.fisheye
    as the reference, inside its valid range: in front of the camera)."""
    n_checked = 0
    for seq in list_sequences(dataset):
        meta = read_sequence_meta(dataset, seq)
        for action in list_actions(dataset, seq):
            a = read_action(dataset, seq, action)
            for v in layout.VIEWS:
                T = a.poses[v].astype(np.float64)
                pc = np.einsum(
                    "nji,nkj->nki", T[:, :3, :3], a.joints_3d.astype(np.float64) - T[:, None, :3, 3]
                )
                vis = a.masks[v].astype(bool)
                sel = vis & (pc[..., 2] > 0.05 * np.linalg.norm(pc, axis=-1))
                intr = meta.intrinsics[v]
                uv, _ = cv2.fisheye.projectPoints(
                    pc[sel][None], np.zeros(3), np.zeros(3), intr.K, intr.d
                )
                err = np.linalg.norm(uv[0] - a.joints_2d[v][sel].astype(np.float64), axis=-1)
                assert err.max(initial=0.0) < 1e-3
                n_checked += int(sel.sum())
                # visible joints lie inside the image and in front of the lens's 95 degree limit
                angle = np.degrees(np.arctan2(np.linalg.norm(pc[..., :2], axis=-1), pc[..., 2]))
                assert (angle[vis] <= 95.0 + 1e-6).all()
                uvv = a.joints_2d[v][vis]
                assert ((uvv > -0.5) & (uvv < 47.5)).all()
    assert n_checked > 100


def _ray_triangle(origin: np.ndarray, dirs: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Möller-Trumbore: distances (R, F) of rays (R, 3) from one origin to triangles (F, 3, 3)
    (inf: no hit)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(dirs[:, None], e2[None])
    det = np.einsum("rfk,fk->rf", p, e1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - tri[:, 0]
    u = np.einsum("fk,rfk->rf", s, p) * inv
    q = np.cross(s, e1)
    w = np.einsum("rk,fk->rf", dirs, q) * inv
    t = np.einsum("fk,fk->f", e2, q)[None] * inv
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
    return np.where(hit, t, np.inf)


def test_visible_joints_are_not_occluded(dataset):
    """An independent ray test (numpy Möller-Trumbore against the posed body and the room):
    nothing but the joint's own limb lies between the camera and a visible joint."""
    preset = _preset()
    plan = plan_dataset(preset, SEED)
    n_vis = n_hidden = 0
    for spec in plan[:2]:
        kit = actor_kit(preset, SEED, spec.actor)
        arrays = action_arrays(preset, SEED, spec, action_motion(preset, SEED, spec), kit)
        room = sequence_room(preset, SEED, [s for s in plan if s.sequence == spec.sequence])
        stored = read_action(dataset, spec.sequence, spec.name)
        np.testing.assert_array_equal(stored.joints_3d, arrays["joints_3d"])
        room_tri = np.asarray(room.mesh.vertices)[np.asarray(room.mesh.faces)]
        for t in (0, 7, 15):
            mesh = kit.body.posed(arrays["T_world_link"][t])
            body_tri = np.asarray(mesh.vertices)[kit.body.faces]
            joints = stored.joints_3d[t].astype(np.float64)
            for v in layout.VIEWS:
                c = stored.poses[v][t, :3, 3].astype(np.float64)
                d = joints - c
                dist = np.linalg.norm(d, axis=-1)
                d /= dist[:, None]
                limit = dist - kit.joint_radius
                hit_body = _ray_triangle(c, d, body_tri) < limit[:, None]  # (J, F)
                foreign = hit_body & ~kit.own_links[:, kit.body.face_link]
                blocked = foreign.any(-1) | (_ray_triangle(c, d, room_tri) < limit[:, None]).any(-1)
                vis = stored.masks[v][t].astype(bool)
                assert not (vis & blocked).any(), [
                    FRAME69.names[j] for j in np.flatnonzero(vis & blocked)
                ]
                n_vis += int(vis.sum())
                n_hidden += int((blocked & kit.filled).sum())
    assert n_vis > 50 and n_hidden > 5  # both outcomes occur: the test can fail


def _filled(kit: ActorKit) -> np.ndarray:
    return np.flatnonzero(kit.filled)


def test_physically_plausible(dataset):
    preset = _preset()
    plan = plan_dataset(preset, SEED)
    bones = {}
    n_stance = 0
    for spec in plan:
        kit = actor_kit(preset, SEED, spec.actor)
        a = read_action(dataset, spec.sequence, spec.name)
        j = a.joints_3d.astype(np.float64)
        filled = _filled(kit)
        # no joint below the floor by more than 1 cm
        assert j[:, filled, 1].min() > -0.01
        arrays = action_arrays(preset, SEED, spec, action_motion(preset, SEED, spec), kit)
        np.testing.assert_array_equal(
            arrays["joints_3d"], a.joints_3d
        )  # the body below is the stored one
        T_link = arrays["T_world_link"]
        # stance: a foot whose joints (ankle, toe, toe tip) stand still near the floor is on it:
        # the lowest point of its sole (the foot box, exactly) within 2 cm
        soles = kit.fk.foot_heights(T_link).numpy()  # (T, 2): right, left
        assert soles.min() > -1e-6
        for k, side in enumerate(("Right", "Left")):
            pts = j[:, [FRAME69.index(f"{side}{n}") for n in ("Foot", "ToeBase", "ToeBase_end")]]
            speed = np.linalg.norm(np.diff(pts, axis=0), axis=-1).max(-1) * preset.fps  # (T-1,)
            # frames 1..T-2 where the foot is still and low (a foot held up in a kick or a
            # flip is still too, at 10+ cm): no foot hovers still a few cm above the floor
            stance = (np.maximum(speed[:-1], speed[1:]) < 0.15) & (soles[1:-1, k] < 0.06)
            assert (soles[1:-1, k][stance] < 0.02).all(), soles[1:-1, k][stance].max()
            n_stance += int(stance.sum())
        # camera centres never inside the body
        centres = torch.from_numpy(
            np.stack([a.poses[c][:, :3, 3] for c in (*layout.VIEWS, layout.MIDDLE)], 1).astype(
                np.float64
            )
        )
        assert float(kit.body.signed_distance(centres, T_link).min()) > 0.0
        # bone lengths, per actor
        for child in filled:
            parent = FRAME69.parents[child]
            if parent >= 0 and kit.filled[parent]:
                length = np.linalg.norm(j[:, child] - j[:, parent], axis=-1)
                bones.setdefault((spec.actor, child), []).append(length)
    assert n_stance > 5
    spread = {k: np.ptp(np.concatenate(v)) for k, v in bones.items()}
    assert max(spread.values()) < 1e-5
    means = {k: float(np.concatenate(v).mean()) for k, v in bones.items()}
    # actors differ in size: some bone differs by more than a millimetre
    assert max(abs(means[(0, c)] - means[(1, c)]) for (actor, c) in means if actor == 0) > 1e-3


def test_images_show_the_body(dataset):
    """The lower half of the image circle sees the body (pixels the renderer marks as body)."""
    preset = _preset()
    plan = plan_dataset(preset, SEED)
    spec = plan[0]
    kit = actor_kit(preset, SEED, spec.actor)
    arrays = action_arrays(preset, SEED, spec, action_motion(preset, SEED, spec), kit)
    from egogeom.synth.action import _renderer, action_lighting

    ren = _renderer(preset, SEED, tuple(s for s in plan if s.sequence == spec.sequence))
    posed = kit.shapes.posed(arrays["T_world_link"][0].numpy())
    T = arrays["poses"]["egocam_left"][0].astype(np.float64)
    light = action_lighting(preset, SEED, spec, ren.room)[0]
    masks: list[np.ndarray] = []
    (clean,) = ren.render(
        posed,
        kit.albedo,
        [(T, kit.rays["left"], kit.head_hits["left"])],
        light,
        vignetting=preset.vignetting,
        rigid=kit.rigid,
        body_masks=masks,
    )
    body = masks[0]
    circle = kit.rays["left"].mask
    assert body[24:].mean() > 3 * body[:24].mean()  # the body is below the horizon
    assert body.mean() > 0.05 and (~body & circle).mean() > 0.2  # body and room both in view
    assert not circle[0, 0] and (clean[0, 0] == 0).all()  # black outside the circle
    # the head's hits precomputed per actor (rigid with the headset) change nothing
    (full,) = ren.render(
        posed, kit.albedo, [(T, kit.rays["left"])], light, vignetting=preset.vignetting
    )
    assert np.abs(full.astype(int) - clean.astype(int)).max() <= 1
    # the stored JPEG is that frame (up to sensor noise and JPEG)
    from egogeom.io.files import decode_jpeg

    jpg = decode_jpeg(
        layout.frame_path(layout.action_dir(dataset, spec.sequence, spec.name), "egocam_left", 0)
    ).astype(float)
    assert np.abs(jpg - clean.astype(float))[circle].mean() < 8.0


# ----------------------------------------------------------------------------- determinism etc.
@pytest.mark.slow  # 14-50 s: make test-all (CI) runs it
def test_same_seed_other_process_and_workers_is_byte_identical(dataset, tmp_path):
    """A fresh process with 2 spawned workers (shard 1/2: two actions, one per worker) writes
    the same bytes as the in-process serial run: annotations, meta, manifest and JPEGs."""
    out = tmp_path / "again"
    proc = _run_cli(out, "--workers", "2", "--shard", "1/2")
    log = proc.communicate(timeout=600)[0].decode()
    assert proc.returncode == 0, log
    fa, fb = _files(dataset), _files(out)
    assert len(fb) > 2 * 2 * 16 and set(fb) <= set(fa)
    assert sum(k.endswith(".npz") for k in fb) == 2 * 9 + 2 * 2  # 2 actions, 2 sequence metas
    different = [k for k in fb if not filecmp.cmp(fa[k], fb[k], shallow=False)]
    assert not different, different[:3]


def test_other_seed_differs(dataset, tmp_path):
    out = tmp_path / "seed8"
    generate_dataset(out, "tiny", SEED + 1, shard=(0, 4), progress=False, **CFG)
    (action,) = [p for p in (out / "actor00_seq1" / "actions").iterdir()]
    a = read_action(out, "actor00_seq1", action.name)
    b = read_action(dataset, "actor00_seq1", list_actions(dataset, "actor00_seq1")[0])
    assert a.joints_3d.shape[1:] == b.joints_3d.shape[1:]
    assert not np.array_equal(a.joints_3d[0], b.joints_3d[0])
    m_a, m_b = read_sequence_meta(out, "actor00_seq1"), read_sequence_meta(dataset, "actor00_seq1")
    assert not np.array_equal(m_a.intrinsics["egocam_left"].K, m_b.intrinsics["egocam_left"].K)


def test_resume_after_sigkill_equals_uninterrupted_run(dataset, tmp_path):
    out = tmp_path / "killed"
    proc = _run_cli(out)
    deadline = time.monotonic() + 300
    done: list[str] = []
    while time.monotonic() < deadline and proc.poll() is None:
        seq = out / "actor00_seq1" / "actions"
        done = (
            [p.name for p in seq.iterdir() if not layout.is_hidden(p.name)] if seq.is_dir() else []
        )
        if done:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    finished = sum(
        len(list_actions(out, s))
        for s in list_sequences(out)
        if layout.actions_dir(out, s).is_dir()
    )
    assert 1 <= finished < 4  # killed mid-run: some actions done, some not
    report = generate_dataset(out, "tiny", SEED, progress=False, **CFG)
    assert report.n_skipped == finished and report.n_generated == 4 - finished
    assert not [p for p in out.rglob("*") if p.name.endswith(".partial") or p.name.endswith(".tmp")]
    _assert_same_tree(dataset, out)
    # a third run does nothing
    again = generate_dataset(out, "tiny", SEED, progress=False, **CFG)
    assert again.n_generated == 0 and again.n_skipped == 4


def _staged_copy(dataset: Path, out: Path) -> Path:
    """A copy of ``dataset`` whose last action of actor01 is back in its staging folder with its
    frames but no arrays, as a run killed while rendering it leaves it; returns the staging."""
    shutil.copytree(dataset, out)
    seq = "actor01_seq1"
    action = list_actions(out, seq)[-1]
    final = layout.action_dir(out, seq, action)
    staging = final.with_name(f".{action}.partial")
    shutil.copytree(final, staging)
    shutil.rmtree(final)
    for p in staging.rglob("*.npz"):
        p.unlink()
    (staging / "n_frames.txt").unlink()
    return staging


def test_resume_reuses_staged_frames(dataset, tmp_path):
    """A staging folder with some frames (a run killed mid-action) is completed, not restarted."""
    out = tmp_path / "staged"
    staging = _staged_copy(dataset, out)
    for v in layout.VIEWS:  # keep frames 0..5 only, as a killed run would
        for p in layout.video_dir(staging, v).glob("*.jpg"):
            if int(p.stem.split("_")[1]) > 5:
                p.unlink()
    report = generate_dataset(out, "tiny", SEED, progress=False, **CFG)
    assert report.n_generated == 1 and report.frames == 16 - 6
    _assert_same_tree(dataset, out)


def test_resume_rewrites_a_staged_frame_cut_short(dataset, tmp_path):
    """A staged JPEG truncated after the kill (a write lost at power failure) is not published:
    the resume writes it again and the dataset equals the uninterrupted one."""
    out = tmp_path / "cut"
    staging = _staged_copy(dataset, out)
    cut = layout.frame_path(staging, "left", 3)
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    report = generate_dataset(out, "tiny", SEED, progress=False, **CFG)
    assert report.n_generated == 1 and report.frames == 16 - 3
    _assert_same_tree(dataset, out)


def test_one_job_per_folder_and_stale_staging_removed(dataset, tmp_path):
    out = tmp_path / "busy"
    shutil.copytree(dataset, out)
    with folder_lock(out, "a test"):
        with pytest.raises(FolderInUseError, match=f"in use by PID {os.getpid()}"):
            generate_dataset(out, "tiny", SEED, progress=False, **CFG)
    seq = out / "actor01_seq1"
    action = list_actions(out, seq.name)[0]
    stale = [seq / ".meta.partial-0badc0de", seq / "actions" / f".{action}.partial"]
    unfinished = seq / "actions" / ".never_planned.partial"  # no final folder: resume state
    for p in (*stale, unfinished):
        p.mkdir()
    report = generate_dataset(out, "tiny", SEED, progress=False, **CFG)
    assert report.n_generated == 0
    assert not any(p.exists() for p in stale) and unfinished.is_dir()


def test_shards_merge_into_the_unsharded_dataset(dataset, tmp_path):
    merged = tmp_path / "merged"
    for k in range(2):
        part = tmp_path / f"shard{k}"
        report = generate_dataset(part, "tiny", SEED, shard=(k, 2), progress=False, **CFG)
        assert report.n_planned == 2
        shutil.copytree(part, merged, dirs_exist_ok=True)  # the meta folders are identical
    _assert_same_tree(dataset, merged)


def test_refuses_another_configuration(dataset, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(dataset, out)
    with pytest.raises(ValueError, match="synth.json"):
        generate_dataset(out, "tiny", SEED + 1, progress=False, **CFG)
    # a sequence meta that differs from what this configuration writes is named
    path = layout.intrinsics_path(out, "actor00_seq1", "egocam_left")
    data = json.loads(path.read_text())
    data["K"][0][0] += 1.0
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="egocam_left.json"):
        ensure_sequence_meta(out, _preset(), SEED, 0, 1)


def test_cli_reports_errors(tmp_path):
    from egogeom.cli import main

    assert (
        main(
            [
                "synth",
                "--out",
                str(tmp_path / "x"),
                "--preset",
                "tiny",
                "--actors",
                "0",
                "--no-progress",
            ]
        )
        == 2
    )
    with pytest.raises(SystemExit):
        main(["synth", "--out", str(tmp_path / "x"), "--shard", "3/2"])


def test_camera_clearance_and_motion_draw():
    preset = _preset()
    spec = plan_dataset(preset, SEED)[0]
    attempt, clearance = motion_draw(preset, SEED, spec)
    assert 0 <= attempt < 16 and clearance >= preset.min_clearance
    kit = actor_kit(preset, SEED, spec.actor)
    m = action_motion(preset, SEED, spec)
    T = kit.fk.link_transforms(m)
    poses = kit.rig.poses(kit.fk.head(m, T).T_world_head)
    c = camera_clearance(kit, T, poses)
    assert c.shape == (spec.n_frames,) and math.isclose(float(c.min()), clearance)
    # moving the cameras into the head gives a negative clearance
    inside = {k: v.clone() for k, v in poses.items()}
    for k in inside:
        inside[k][:, :3, 3] = kit.fk.head(m, T).centre
    assert float(camera_clearance(kit, T, inside).max()) < 0


def test_cached_kits_change_no_byte(dataset, tmp_path):
    """An action made in a fresh process (shard 3/4: only the last action, nothing cached)
    equals the same action made by the session's process after the other three (its actor's
    kit, the room, the sequence's motions and the renderer cached across actions)."""
    out = tmp_path / "alone"
    proc = _run_cli(out, "--shard", "3/4")
    log = proc.communicate(timeout=600)[0].decode()
    assert proc.returncode == 0, log
    plan = plan_dataset(_preset(), SEED)
    last = plan[3]
    folder = Path(last.sequence) / "actions" / last.name
    fa = _files(dataset / folder)
    fb = _files(out / folder)
    assert sorted(fa) == sorted(fb) and len(fb) > 2 * 16
    different = [k for k in fb if not filecmp.cmp(fa[k], fb[k], shallow=False)]
    assert not different, different[:3]
