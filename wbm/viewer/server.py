"""Serve a `SceneGraph` in the browser with viser.

Drawing. Mesh tracks that share a geometry and a role become one batched
(instanced) mesh node: the geometry goes to the browser once, and a frame
update sends only the instance poses (for the G1: 49 nodes, whatever the number
of robots side by side; the reference robot gets 49 more). Every pose is
resampled onto the timeline when the server starts (`_resample`), so showing a
frame is array indexing plus one
message per moving node, inside `server.atomic()` so the browser applies a
frame at once. Contacts are batched cones and spheres (hidden slots get scale
0); hands are line segments; wrist frames batched axes. Measured here
(benchmarks/viewer.py): 3-5 ms per frame for one G1, 5-19 ms for eight, with a
headless browser connected; `ViserUrdf.update_cfg` costs ~25 ms for one.

GUI: a timeline slider, play/pause, speed, loop and a frame counter; one
checkbox per kind of node; a metrics panel with each layer's per-frame values
when any layer has metrics; the layers' labels and info.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time

import numpy as np
import viser

from wbm.terminal import count
from wbm.viewer.scene_graph import (
    CONTACT_RADIUS,
    DISPLAY_MU,
    VIEW_DIRECTION,
    MeshTrack,
    SceneGraph,
    cone_geometry,
    info_json,
)
from wbm.viewer.meshes import decimate_mesh, quat_z_to, sphere_mesh

DEFAULT_MESH_CELL = 0.003  # m
SPEEDS = ("0.25", "0.5", "1", "2", "4")
ROLE_LABELS = {
    "robot": "robot",
    "robot_ref": "reference robot (translucent)",
    "object": "objects",
    "object_ref": "reference objects (translucent)",
    "table": "table",
    "hand_robot": "retargeted robot hands",
    "footstep": "planned footsteps",
    "skeleton": "human hand skeleton",
    "contact_human": "human contacts + cones",
    "contact_robot": "robot contacts + cones",
    "wrist_target": "wrist targets",
    "wrist": "achieved wrists",
    "human_wrist": "human wrists",
    "label": "layer labels",
}
CAMERA_FOV_DEG = 45.0  # vertical (viser: 75): a farther, narrower view keeps a row of layers at one scale
PANEL_FRACTION = 0.3  # of the page width covered by viser's control panel (right edge) at 1280 px
FRAME_MARGIN = 0.35  # m around the content
LABEL_CLEARANCE = 0.15  # m from a layer's top to its label


def layer_bounds(layer) -> tuple[np.ndarray, np.ndarray]:
    """`(lo (3,), hi (3,))` of one layer's node origins over all frames (tables left out), its offset included."""
    pts = [m.pos_w.reshape(-1, 3) for m in layer.meshes if m.role != "table"]
    pts += [s.points_w.reshape(-1, 3) for s in layer.skeletons] + [f.pos_w.reshape(-1, 3) for f in layer.frames]
    allp = np.concatenate(pts + [layer.offset_w[None]])
    return allp.min(axis=0), allp.max(axis=0)


def camera_pose(graph: SceneGraph, aspect: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    """`(position (3,), look_at (3,))` of the initial camera: from the front, as close as lets the
    whole content (with `FRAME_MARGIN`) fit the part of a `aspect` (width / height) page left of
    viser's panel. The layers stand side by side along y, so the row spans the picture's width."""
    lo, hi = graph.bounds()
    lo, hi = lo - FRAME_MARGIN, hi + FRAME_MARGIN
    center = (lo + hi) / 2.0
    tan_v = np.tan(np.radians(CAMERA_FOV_DEG) / 2.0)
    tan_h = tan_v * aspect * (1.0 - PANEL_FRACTION)  # the visible part of the page
    direction = np.asarray(VIEW_DIRECTION) / np.linalg.norm(VIEW_DIRECTION)
    half_w, half_h, half_d = (hi - lo) / 2.0
    dist = max(half_w / tan_h, half_h / tan_v) + half_d
    # Aim right of the content by the panel's half share, so that the content centres in the visible part.
    look_at = center + np.array([0.0, PANEL_FRACTION * dist * tan_v * aspect, 0.0])
    return look_at + dist * direction, look_at


@contextlib.contextmanager
def _quiet_viser(quiet: bool):
    """Hold back what viser prints through rich's global console (its "viser" banner with the URL when it starts,
    "Server stopped" when it stops), which its `verbose=False` leaves on; `wbm view` prints its own line with the
    URL. wbm's own consoles are other `Console` objects and keep printing."""
    import rich

    console = rich.get_console()
    was = console.quiet
    console.quiet = was or quiet
    try:
        yield
    finally:
        console.quiet = was


@dataclasses.dataclass
class _Batch:
    """One batched mesh node: instances of one geometry, resampled onto the timeline."""

    name: str
    role: str
    tracks: list[MeshTrack]
    pos: np.ndarray  # (K or 1, N, 3) float32
    quat: np.ndarray  # (K or 1, N, 4)
    handle: object = None


def _resample(values: list[np.ndarray], layer_index: list[int], frames: np.ndarray) -> np.ndarray:
    """Stack per-track arrays `(T_i, ...)` onto the timeline: `(K, N, ...)` (or `(1, N, ...)` if all static)."""
    if all(v.shape[0] == 1 for v in values):
        return np.stack([v[0] for v in values])[None].astype(np.float32)
    cols = [v[np.minimum(frames[:, li], v.shape[0] - 1)] for v, li in zip(values, layer_index)]
    return np.stack(cols, axis=1).astype(np.float32)


class ViewerServer:
    """A viser server showing `graph` (starts serving on construction).

    Args:
      graph: what to show.
      host, port: where to listen (viser takes the next free port if `port` is taken).
      mesh_cell: robot meshes are simplified by vertex clustering on a grid of
        this size (m) before they are sent; 0 sends them whole. The G1's 461k
        URDF triangles become 124k at 3 mm (97k at 4 mm, 64k at 6 mm).
      verbose: let viser print (its banner and connection messages; `wbm view --debug`).
    """

    def __init__(
        self, graph: SceneGraph, host: str = "127.0.0.1", port: int = 8080, mesh_cell: float = DEFAULT_MESH_CELL, verbose: bool = False
    ) -> None:
        self.graph = graph
        self.mesh_cell = float(mesh_cell)
        self.num_frames = graph.num_frames
        self.fps = graph.fps
        # (K, L): each layer's frame at every timeline frame.
        self._frames = np.array([graph.layer_frames(k) for k in range(self.num_frames)], dtype=np.int64)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._playing = False
        self._play_t0 = 0.0
        self._play_frame0 = 0
        self.frame = -1
        self.verbose = verbose
        with _quiet_viser(not verbose):
            self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server.scene.set_up_direction("+z")
        self._build_scene()
        self._build_gui()
        self._place_camera()
        self.show_frame(0)
        self._thread = threading.Thread(target=self._playback_loop, name="wbm-view-playback", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ setup

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.server.get_port()}"

    def _build_scene(self) -> None:
        scene = self.server.scene
        lo, hi = self.graph.bounds()
        size = float(max(4.0, 2.0 * np.max(np.abs(np.concatenate([lo[:2], hi[:2]]))) + 2.0))
        scene.add_grid("/grid", width=size, height=size, plane="xy", cell_size=0.25, section_size=1.0)
        self._role_nodes: dict[str, list] = {}
        # Mesh batches: group by (geometry, role) so that instances share a node.
        groups: dict[tuple[str, str], list[tuple[int, MeshTrack]]] = {}
        for li, layer in enumerate(self.graph.layers):
            for track in layer.meshes:
                groups.setdefault((track.geometry.key, track.role), []).append((li, track))
        self._batches: list[_Batch] = []
        for i, ((_, role), members) in enumerate(groups.items()):
            tracks = [t for _, t in members]
            lidx = [li for li, _ in members]
            batch = _Batch(
                name=f"/{role}/{i}",
                role=role,
                tracks=tracks,
                pos=_resample([t.pos_w for t in tracks], lidx, self._frames),
                quat=_resample([t.quat_w for t in tracks], lidx, self._frames),
            )
            geom = tracks[0].geometry
            opacity = tracks[0].opacity
            verts, faces = geom.vertices, geom.faces
            if geom.shape == "mesh":
                verts, faces = decimate_mesh(verts, faces, self.mesh_cell)
            batch.handle = scene.add_batched_meshes_simple(
                batch.name,
                vertices=verts,
                faces=faces,
                batched_wxyzs=batch.quat[0],
                batched_positions=batch.pos[0],
                batched_colors=np.array([t.rgb for t in tracks]),
                opacity=None if opacity >= 1.0 else opacity,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )
            self._batches.append(batch)
            self._role_nodes.setdefault(role, []).append(batch.handle)
        self._build_contacts()
        self._build_skeletons()
        self._build_frames()
        self._build_labels()

    def _build_labels(self) -> None:
        """Each layer's number and label floating above it (the Metrics and Layers panels use the numbers)."""
        self.layer_labels: list[tuple[str, np.ndarray]] = []
        handles = []
        for i, layer in enumerate(self.graph.layers):
            text = f"{i}: {layer.label}"
            lo, hi = layer_bounds(layer)
            pos = np.array([(lo[0] + hi[0]) / 2.0, layer.offset_w[1], hi[2] + LABEL_CLEARANCE])
            self.layer_labels.append((text, pos))
            handles.append(self.server.scene.add_label(f"/labels/{i}", text, position=tuple(pos), anchor="bottom-center"))
        self._role_nodes["label"] = handles

    def _build_contacts(self) -> None:
        """One cone batch and one sphere batch per role (human / robot)."""
        scene = self.server.scene
        cone = cone_geometry()
        sph_v, sph_f = sphere_mesh(CONTACT_RADIUS, rings=6, segments=10)
        self._contact_nodes = []
        for role in ("human", "robot"):
            tracks = [(li, c) for li, layer in enumerate(self.graph.layers) for c in layer.contacts if c.role == role]
            if not tracks:
                continue
            cols = [c.pos_w[self._frames[:, li].clip(max=c.pos_w.shape[0] - 1)] for li, c in tracks]
            pos = np.concatenate(cols, axis=1).astype(np.float32)  # (K, N, 3)
            normal = np.concatenate([c.normal_w[self._frames[:, li].clip(max=c.normal_w.shape[0] - 1)] for li, c in tracks], axis=1)
            mask = np.concatenate([c.mask[self._frames[:, li].clip(max=c.mask.shape[0] - 1)] for li, c in tracks], axis=1)
            quat = quat_z_to(-normal).astype(np.float32)  # cone axis along the outward normal
            scale = mask.astype(np.float32)  # (K, N): 0 hides a slot
            rgb = np.array(tracks[0][1].rgb)
            cone_h = scene.add_batched_meshes_simple(
                f"/contact_{role}/cones",
                vertices=cone.vertices,
                faces=cone.faces,
                batched_wxyzs=quat[0],
                batched_positions=pos[0],
                batched_scales=scale[0],
                batched_colors=rgb,
                opacity=0.45,
                side="double",
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )
            pts_h = scene.add_batched_meshes_simple(
                f"/contact_{role}/points",
                vertices=sph_v,
                faces=sph_f,
                batched_wxyzs=quat[0],
                batched_positions=pos[0],
                batched_scales=scale[0],
                batched_colors=rgb,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )
            self._contact_nodes.append((pos, quat, scale, cone_h, pts_h))
            self._role_nodes.setdefault(f"contact_{role}", []).extend([cone_h, pts_h])

    def _build_skeletons(self) -> None:
        scene = self.server.scene
        self._skeleton_nodes = []
        for li, layer in enumerate(self.graph.layers):
            for s in layer.skeletons:
                pts = s.points_w[self._frames[:, li].clip(max=s.points_w.shape[0] - 1)].astype(np.float32)  # (K, P, 3)
                segs = pts[:, s.bones]  # (K, B, 2, 3)
                colors = np.repeat(s.bone_rgb[:, None, :], 2, axis=1)
                handle = scene.add_line_segments(s.name, points=segs[0], colors=colors, thickness=0.004)
                joints = scene.add_point_cloud(
                    s.name + "/joints", points=pts[0], colors=(240, 240, 240), point_size=0.008, point_shape="circle"
                )
                self._skeleton_nodes.append((segs, pts, handle, joints))
                self._role_nodes.setdefault("skeleton", []).extend([handle, joints])

    def _build_frames(self) -> None:
        scene = self.server.scene
        self._frame_nodes = []
        for li, layer in enumerate(self.graph.layers):
            for f in layer.frames:
                idx = self._frames[:, li].clip(max=f.pos_w.shape[0] - 1)
                pos, quat = f.pos_w[idx].astype(np.float32), f.quat_w[idx].astype(np.float32)  # (K, M, 3), (K, M, 4)
                # Hidden frames (untracked targets) are drawn at scale 0; None when all are shown.
                scales = None if f.visible is None else np.asarray(f.visible, np.float32)[idx]  # (K, M)
                handle = scene.add_batched_axes(
                    f.name, batched_wxyzs=quat[0], batched_positions=pos[0],
                    batched_scales=None if scales is None else scales[0],
                    axes_length=f.axes_length, axes_radius=f.axes_length * 0.06
                )
                self._frame_nodes.append((pos, quat, scales, handle))
                self._role_nodes.setdefault(f.role, []).append(handle)

    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Timeline"):
            self._counter = gui.add_markdown("")
            self._slider = gui.add_slider("frame", min=0, max=max(self.num_frames - 1, 1), step=1, initial_value=0)
            self._play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self._speed = gui.add_dropdown("speed", SPEEDS, initial_value="1")
            self._loop = gui.add_checkbox("loop", initial_value=True)
        self._slider.on_update(lambda _: self.show_frame(int(self._slider.value)))
        self._play_button.on_click(lambda _: self.set_playing(not self._playing))
        self._speed.on_update(lambda _: self._restart_clock())
        with gui.add_folder("Show"):
            for role, handles in self._role_nodes.items():
                box = gui.add_checkbox(ROLE_LABELS.get(role, role), initial_value=True)

                def toggle(_, handles=handles, box=box) -> None:
                    for h in handles:
                        h.visible = box.value

                box.on_update(toggle)
        self._metric_md = None
        if any(layer.metrics for layer in self.graph.layers):
            with gui.add_folder("Metrics"):
                self._metric_md = gui.add_markdown("")
        with gui.add_folder("Layers", expand_by_default=False):
            lines = []
            for i, layer in enumerate(self.graph.layers):
                off = layer.offset_w
                lines.append(
                    f"**{i}: {layer.label}** ({layer.kind}, {layer.num_frames} frames at {layer.fps:g} fps, "
                    f"y offset {off[1]:+.2f} m)\n\n```\n{info_json(layer)}\n```"
                )
            gui.add_markdown("\n\n".join(lines) + f"\n\nFriction cones drawn with display mu = {DISPLAY_MU}.")

    def _place_camera(self) -> None:
        position, look_at = camera_pose(self.graph)
        self.server.initial_camera.fov = np.radians(CAMERA_FOV_DEG)
        self.server.initial_camera.look_at = tuple(look_at)
        self.server.initial_camera.position = tuple(position)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    # ---------------------------------------------------------------- drawing

    def show_frame(self, frame: int) -> None:
        """Draw timeline frame `frame` (clamped); moves the slider if needed."""
        frame = int(np.clip(frame, 0, self.num_frames - 1))
        with self._lock:
            if frame != self._slider.value:
                self._slider.value = frame  # calls back into show_frame (re-entrant lock); it draws
                return
            with self.server.atomic():
                for b in self._batches:
                    if b.pos.shape[0] > 1:
                        b.handle.batched_positions = b.pos[frame]
                        b.handle.batched_wxyzs = b.quat[frame]
                for pos, quat, scale, cone_h, pts_h in self._contact_nodes:
                    for h in (cone_h, pts_h):
                        h.batched_positions = pos[frame]
                        h.batched_wxyzs = quat[frame]
                        h.batched_scales = scale[frame]
                for segs, pts, handle, joints in self._skeleton_nodes:
                    handle.points = segs[frame]
                    joints.points = pts[frame]
                for pos, quat, scales, handle in self._frame_nodes:
                    handle.batched_positions = pos[frame]
                    handle.batched_wxyzs = quat[frame]
                    if scales is not None:
                        handle.batched_scales = scales[frame]
                self._update_text(frame)
            self.frame = frame

    def _update_text(self, frame: int) -> None:
        t = frame / self.fps
        total = (self.num_frames - 1) / self.fps
        self._counter.content = f"frame **{frame}** / {self.num_frames - 1} · {t:.2f} s / {total:.2f} s"
        if self._metric_md is None:
            return
        lf = self._frames[frame]
        rows = []
        for li, layer in enumerate(self.graph.layers):
            for name, values in layer.metrics.items():
                rows.append(f"| {li} | {name} | {values[min(lf[li], len(values) - 1)]:.4g} |")
        self._metric_md.content = "| layer | metric | value |\n|---|---|---|\n" + "\n".join(rows)

    # --------------------------------------------------------------- playback

    def _restart_clock(self) -> None:
        self._play_t0 = time.perf_counter()
        self._play_frame0 = max(self.frame, 0)

    def set_playing(self, playing: bool) -> None:
        with self._lock:
            if playing and self.frame >= self.num_frames - 1 and not self._loop.value:
                self.show_frame(0)
            self._playing = playing
            self._restart_clock()
            self._play_button.label = "Pause" if playing else "Play"
            self._play_button.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def _playback_loop(self) -> None:
        """Real-time playback: the frame follows the wall clock (frames are skipped if drawing is slow)."""
        while not self._stop.is_set():
            if not self._playing:
                time.sleep(0.02)
                continue
            speed = float(self._speed.value)
            elapsed = time.perf_counter() - self._play_t0
            frame = self._play_frame0 + int(elapsed * self.fps * speed)
            if frame >= self.num_frames:
                if self._loop.value:
                    frame %= self.num_frames
                    self._play_t0 = time.perf_counter()
                    self._play_frame0 = frame
                else:
                    frame = self.num_frames - 1
                    self.set_playing(False)
            if frame != self.frame:
                self.show_frame(frame)
            time.sleep(max(0.0, 1.0 / (self.fps * speed) * 0.5))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        with _quiet_viser(not self.verbose):
            self.server.stop()


def serving_line(url: str, num_layers: int, num_frames: int, fps: float) -> str:
    """What `wbm view` prints once the viewer is up."""
    return f"wbm view: {url}  ({count(num_layers, 'layer')}, {count(num_frames, 'frame')} at {fps:g} fps; Ctrl-C to stop)"


def serve(graph: SceneGraph, host: str = "127.0.0.1", port: int = 8080, mesh_cell: float = DEFAULT_MESH_CELL,
          verbose: bool = False) -> None:
    """Serve until Ctrl-C (`verbose`: as `ViewerServer`'s)."""
    viewer = ViewerServer(graph, host=host, port=port, mesh_cell=mesh_cell, verbose=verbose)
    print(serving_line(viewer.url, len(graph.layers), viewer.num_frames, viewer.fps), flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
