"""An interactive 3D viewer of one action in the browser (optional extra ``view``: viser).

:func:`start_viewer` serves an :class:`~egogeom.viz.action_scene.ActionScene` with
`viser <https://viser.studio>`_: the floor (y = 0) and the world axes; the rig frames L, R, M and
F of the ground truth as labelled axes, the tracked (on-device) M beside them with a line to the
ground-truth M (the tracking error); both fisheye cameras as frustums whose texture is the
current image with every skeleton projected onto it through the egogeom camera model; the
ground-truth skeleton and every prediction source, each in its colour, with penetrating joints in
red and foot joints in contact as larger discs on the floor. The GUI holds the timeline (frame
slider, play, speed), a toggle per skeleton, the per-frame MPJPE of each source and both views.

viser is imported when a viewer starts, so ``import egogeom.viz`` never needs it.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom import se3
from egogeom.io import layout
from egogeom.viz.action_scene import RIG_FRAMES, ActionScene, Track, draw_projections

__all__ = [
    "Viewer",
    "start_viewer",
    "node_names",
    "import_viser",
    "wait_for_client",
    "headless_screenshot",
]

#: Drawn frustum opening: a fisheye's field of view (past 180 degrees) has no frustum.
FRUSTUM_FOV_DEG = 100.0
PENETRATION_COLOUR = (255, 0, 0)
CONTACT_COLOUR = (255, 210, 0)
TRACKED_COLOUR = (255, 120, 0)


def import_viser() -> Any:
    """The ``viser`` module, or an ImportError that says how to install it."""
    try:
        import viser
    except ImportError as err:
        raise ImportError('egogeom view needs viser: pip install -e ".[view]"') from err
    return viser


def slug(name: str) -> str:
    """A track name as a scene-tree path component."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "source"


def node_names(scene: ActionScene) -> list[str]:
    """The scene-tree nodes a viewer of ``scene`` creates (the browser test checks them)."""
    names = ["/floor", "/world_axes"]
    names += [f"/rig/{f}" for f in RIG_FRAMES] + [f"/rig/{f}/label" for f in RIG_FRAMES]
    names += ["/tracked/M", "/tracked/M/label", "/tracked/offset"]
    names += [f"/cameras/{v}" for v in layout.VIEWS]
    for t in scene.tracks:
        s = f"/skeletons/{slug(t.name)}"
        names += [f"{s}/bones", f"{s}/joints", f"{s}/penetration", f"{s}/contact"]
    return names


def _wxyz(T: np.ndarray) -> np.ndarray:
    R = torch.from_numpy(np.asarray(T, dtype=np.float64)[:3, :3])
    return se3.matrix_to_quaternion(se3.project_to_so3(R)).numpy()


@dataclass
class Viewer:
    """A running viewer.

    Attributes:
        server: the ``viser.ViserServer``.
        scene: what it shows.
        nodes: scene-tree name -> viser handle (names as :func:`node_names`).
        gui: GUI element name (``frame``, ``play``, ``fps``, ``show:<track>``, ``mpjpe``, the
            views) -> viser handle.
        frame: the frame shown now.
    """

    server: Any
    scene: ActionScene
    nodes: dict[str, Any] = field(default_factory=dict)
    gui: dict[str, Any] = field(default_factory=dict)
    frame: int = 0
    _stop: threading.Event = field(default_factory=threading.Event)
    _lock: threading.RLock = field(default_factory=threading.RLock)
    _player: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.server.get_port()}"

    def set_frame(self, t: int) -> None:
        """Shows frame ``t`` (0 <= t < T): moves the timeline, which redraws everything."""
        if not 0 <= int(t) < self.scene.n_frames:
            raise ValueError(f"frame: expected 0 <= frame < {self.scene.n_frames}, got {t}")
        if self.gui["frame"].value == int(t):
            self.redraw()
        else:
            self.gui["frame"].value = int(t)

    def stop(self) -> None:
        """Stops playback and the server."""
        self._stop.set()
        if self._player is not None:
            self._player.join(timeout=2.0)
        self.server.stop()

    # ------------------------------------------------------------------ drawing
    def _shown(self) -> list[bool]:
        return [bool(self.gui[f"show:{t.name}"].value) for t in self.scene.tracks]

    def redraw(self) -> None:
        """Draws the current frame (``gui["frame"]``) with the current toggles."""
        with self._lock, self.server.atomic():
            t = min(int(self.gui["frame"].value), self.scene.n_frames - 1)
            self.frame = t
            sc = self.scene
            for f in RIG_FRAMES:
                self._pose(f"/rig/{f}", sc.frames[f][t])
                self.nodes[f"/rig/{f}/label"].position = _label_offset(sc.frames, f, t)
            self._pose("/tracked/M", sc.tracked["M"][t])
            up = np.array([0.0, 0.14, 0.0])  # above the ground-truth M's label
            self.nodes["/tracked/M/label"].position = sc.tracked["M"][t][:3, :3].T @ up
            seg = np.stack([sc.frames["M"][t][:3, 3], sc.tracked["M"][t][:3, 3]])[None]
            self.nodes["/tracked/offset"].points = seg.astype(np.float32)
            shown = self._shown()
            imgs = sc.images(t)
            for k, v in enumerate(layout.VIEWS):
                self._pose(f"/cameras/{v}", sc.frames[RIG_FRAMES[k]][t])
                drawn = draw_projections(sc, imgs[k], t, v, shown)
                self.nodes[f"/cameras/{v}"].image = drawn
                self.gui[f"view:{v}"].image = drawn
            highlights = bool(self.gui["highlights"].value)
            for track, on in zip(sc.tracks, shown, strict=True):
                self._track(track, t, on, highlights)
            self.gui["mpjpe"].content = self._table(t)

    def _pose(self, name: str, T: np.ndarray) -> None:
        h = self.nodes[name]
        h.position = np.asarray(T[:3, 3], dtype=np.float64)
        h.wxyz = _wxyz(T)

    def _track(self, track: Track, t: int, on: bool, highlights: bool) -> None:
        s = f"/skeletons/{slug(track.name)}"
        here = on and bool(track.predicted[t])
        p = track.joints[t] if track.predicted[t] else np.zeros_like(track.joints[0])
        bones = np.array(track.bones, dtype=np.int64).reshape(-1, 2)
        self.nodes[f"{s}/bones"].points = p[bones].astype(np.float32)
        used = np.unique(bones)
        self.nodes[f"{s}/joints"].points = p[used].astype(np.float32)
        for kind, mask, lift in (
            ("penetration", track.penetrating[t], None),
            ("contact", track.contact[t], 0.0),
        ):
            h = self.nodes[f"{s}/{kind}"]
            pts = p[mask].copy()
            if lift is not None:
                pts[:, 1] = lift  # the contact point on the floor, under the joint
            h.visible = here and highlights and len(pts) > 0
            if len(pts):
                h.points = pts.astype(np.float32)
                h.colors = np.tile(np.asarray(h.colors).reshape(-1, 3)[:1], (len(pts), 1))
        for part in ("bones", "joints"):
            self.nodes[f"{s}/{part}"].visible = here

    def _table(self, t: int) -> str:
        rows = ["| skeleton | MPJPE now (mm) | mean (mm) |", "|---|---:|---:|"]
        for track in self.scene.tracks[1:]:
            now = track.mpjpe[t]
            mean = np.nanmean(track.mpjpe) if track.predicted.any() else np.nan
            rows.append(
                f"| {track.name} | {'-' if np.isnan(now) else f'{now:.1f}'} | "
                f"{'-' if np.isnan(mean) else f'{mean:.1f}'} |"
            )
        if len(rows) == 2:
            rows.append("| (no prediction) | - | - |")
        T_gt, T_tr = self.scene.frames["M"][t], self.scene.tracked["M"][t]
        d = 1000.0 * float(np.linalg.norm(T_gt[:3, 3] - T_tr[:3, 3]))
        ang = se3.geodesic_angle(torch.from_numpy(T_gt[:3, :3]), torch.from_numpy(T_tr[:3, :3]))
        rows.append("")
        rows.append(
            f"frame {t} / {self.scene.n_frames - 1}; tracked M is {d:.1f} mm and "
            f"{float(torch.rad2deg(ang)):.2f} deg from the ground truth"
        )
        return "\n".join(rows)


def _label_offset(frames: dict[str, np.ndarray], f: str, t: int, gap: float = 0.07) -> np.ndarray:
    """Where frame ``f``'s label sits, in its own coordinates: L and R are centimetres from M, so
    their labels move sideways away from M, M's up and F's just above the floor."""
    T = frames[f][t]
    if f in ("L", "R"):
        d = T[:3, 3] - frames["M"][t][:3, 3]
        d[1] = 0.0  # horizontal
        n = float(np.linalg.norm(d))
        d = gap * d / n if n > 1e-6 else np.zeros(3)
    else:
        d = np.array([0.0, gap if f == "M" else 0.02, 0.0])
    return T[:3, :3].T @ d  # world offset -> the frame's coordinates


def _centre(scene: ActionScene) -> np.ndarray:
    gt = scene.ground_truth.joints
    return np.asarray(gt.reshape(-1, 3).mean(0), dtype=np.float64)


def _add_scene(v: Viewer) -> None:
    sc, api = v.scene, v.server.scene
    api.set_up_direction("+y")
    c = _centre(sc)
    span = float(np.ptp(sc.ground_truth.joints.reshape(-1, 3)[:, [0, 2]], axis=0).max()) + 2.0
    n = v.nodes
    n["/floor"] = api.add_grid(
        "/floor",
        span,
        span,
        plane="xz",
        cell_size=0.25,
        section_size=1.0,
        position=(c[0], 0.0, c[2]),
        plane_color=(235, 235, 235),
        plane_opacity=0.6,
    )
    n["/world_axes"] = api.add_frame("/world_axes", axes_length=0.3, axes_radius=0.008)
    for f in RIG_FRAMES:
        n[f"/rig/{f}"] = api.add_frame(f"/rig/{f}", axes_length=0.1, axes_radius=0.004)
        n[f"/rig/{f}/label"] = api.add_label(f"/rig/{f}/label", f, position=(0.0, 0.0, 0.0))
    n["/tracked/M"] = api.add_frame(
        "/tracked/M", axes_length=0.07, axes_radius=0.003, origin_color=TRACKED_COLOUR
    )
    n["/tracked/M/label"] = api.add_label("/tracked/M/label", "M tracked", anchor="bottom-left")
    n["/tracked/offset"] = api.add_line_segments(
        "/tracked/offset", np.zeros((1, 2, 3)), TRACKED_COLOUR, thickness=0.004
    )
    for k, view in enumerate(layout.VIEWS):
        w, h = sc.image_size[view]
        n[f"/cameras/{view}"] = api.add_camera_frustum(
            f"/cameras/{view}",
            np.deg2rad(FRUSTUM_FOV_DEG),
            w / h,
            scale=0.1,
            thickness=0.003,
            color=(60, 60, 60) if k == 0 else (120, 120, 120),
            image=np.zeros((h, w, 3), dtype=np.uint8),
        )
    for track in sc.tracks:
        s = f"/skeletons/{slug(track.name)}"
        m = max(1, len(track.bones))
        n[f"{s}/bones"] = api.add_line_segments(
            f"{s}/bones", np.zeros((m, 2, 3)), track.colour, thickness=0.012
        )
        n[f"{s}/joints"] = api.add_point_cloud(
            f"{s}/joints", np.zeros((1, 3)), track.colour, point_size=0.03, point_shape="circle"
        )
        for kind, colour, size in (
            ("penetration", PENETRATION_COLOUR, 0.05),
            ("contact", CONTACT_COLOUR, 0.07),
        ):  # the highlights, shown by the per-frame update
            n[f"{s}/{kind}"] = api.add_point_cloud(
                f"{s}/{kind}", np.zeros((1, 3)), colour, point_size=size, point_shape="circle",
                visible=False,
            )  # fmt: skip
    # look at the body from the front-right, above, far enough for its whole path
    target = np.array([c[0], max(0.6, 0.8 * c[1]), c[2]])
    reach = 0.8 + 0.5 * (span - 2.0)
    v.server.initial_camera.look_at = tuple(target)
    v.server.initial_camera.position = tuple(target + reach * np.array([1.0, 0.7, 1.2]))
    v.server.initial_camera.up = (0.0, 1.0, 0.0)


def _add_gui(v: Viewer, fps: float) -> None:
    sc, gui = v.scene, v.server.gui
    g = v.gui
    with gui.add_folder("Timeline"):
        g["frame"] = gui.add_slider("frame", 0, max(sc.n_frames - 1, 1), 1, 0)
        g["play"] = gui.add_checkbox("play", False)
        g["fps"] = gui.add_slider("speed (fps)", 1.0, 60.0, 1.0, float(fps))
    with gui.add_folder("Skeletons"):
        for track in sc.tracks:
            label = f"{track.name} (rgb {track.colour[0]},{track.colour[1]},{track.colour[2]})"
            g[f"show:{track.name}"] = gui.add_checkbox(label, True)
        g["highlights"] = gui.add_checkbox("penetration / contact", True)
        g["mpjpe"] = gui.add_markdown("")
    with gui.add_folder("Fisheye views"):
        for view in layout.VIEWS:
            w, h = sc.image_size[view]
            g[f"view:{view}"] = gui.add_image(np.zeros((h, w, 3), np.uint8), label=view)
    redraw: Callable[[Any], None] = lambda _event: v.redraw()  # noqa: E731
    for key, h in g.items():
        if key in ("frame", "highlights") or key.startswith("show:"):
            h.on_update(redraw)


def _play(v: Viewer) -> None:
    """Advances the timeline while ``play`` is on, at ``fps`` frames per second."""
    while not v._stop.is_set():
        fps = float(v.gui["fps"].value)
        if v.gui["play"].value and v.scene.n_frames > 1:
            v.gui["frame"].value = (int(v.gui["frame"].value) + 1) % v.scene.n_frames
        v._stop.wait(1.0 / max(fps, 1.0))


def start_viewer(
    scene: ActionScene,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    frame: int = 0,
    fps: float = 30.0,
) -> Viewer:
    """Serves ``scene`` at ``http://host:port`` (``port=0``: any free port; ``Viewer.url``)
    showing ``frame``; returns at once (the server runs in its own threads; ``Viewer.stop``).

    Raises:
        ImportError: viser is not installed.
        ValueError: ``frame`` out of range.
    """
    if not 0 <= frame < scene.n_frames:
        raise ValueError(f"frame: expected 0 <= frame < {scene.n_frames}, got {frame}")
    viser = import_viser()
    server = viser.ViserServer(host=host, port=port, verbose=False)
    try:
        v = Viewer(server, scene)
        server.gui.configure_theme(control_width="large")
        _add_scene(v)
        _add_gui(v, fps)
        v.set_frame(frame)
        v._player = threading.Thread(target=_play, args=(v,), daemon=True, name="egogeom-play")
        v._player.start()
    except BaseException:
        server.stop()
        raise
    return v


def wait_for_client(v: Viewer, timeout_s: float = 30.0) -> Any:
    """The first connected browser's ``ClientHandle`` once it has drawn everything sent so far
    (a render request is answered after the scene messages before it); TimeoutError if none
    connects in ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not v.server.get_clients():
        if time.monotonic() > end:
            raise TimeoutError(f"no browser connected to {v.url} in {timeout_s:.0f} s")
        time.sleep(0.05)
    client = next(iter(v.server.get_clients().values()))
    client.get_render(64, 64, timeout=max(1.0, end - time.monotonic()))
    return client


def headless_screenshot(
    v: Viewer,
    path: Path | str,
    *,
    frame: int | None = None,
    size: tuple[int, int] = (1280, 800),
    timeout_s: float = 60.0,
) -> Path:
    """Opens the viewer in headless Chromium (:mod:`egogeom.viz.browser`), shows ``frame``
    (default: the current one) and writes a PNG of the page (GUI included) to ``path``
    atomically; returns the path."""
    from egogeom.atomic import atomic_write_bytes
    from egogeom.viz.browser import headless_page, settled_screenshot

    if frame is not None:
        v.set_frame(frame)
    with headless_page(v.url, size=size, timeout_s=timeout_s) as page:
        page.wait_for_selector("canvas")
        # the client's toasts (e.g. "software WebGL rendering detected") are not the scene
        page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
        wait_for_client(v, timeout_s)
        png = settled_screenshot(page)
    return atomic_write_bytes(path, png)
