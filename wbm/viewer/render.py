"""Draw a `SceneGraph` without a browser: MuJoCo's offscreen renderer -> PNG, GIF or MP4.

The GL context is made here, not by `mujoco.Renderer`, because mujoco picks
its GL backend once, from `MUJOCO_GL`, when it is first imported (before this
module runs). Backends: `MUJOCO_GL` when set (egl or osmesa), else the first
that works of EGL (Mesa's llvmpipe on a machine without a GPU: Debian's
libegl1 + libgl1-mesa-dri) and OSMesa (libosmesa6). Each candidate is tried in
a subprocess first, because PyOpenGL binds its platform at first import and a
failed EGL import would block OSMesa in this process.

What is drawn: the floor and sky of `wbm.sim.scene` (`render_model`, which
holds every robot mesh of the graph as an asset), then every node of the
graph as an extra scene geom: robot meshes by their mesh id,
object parts and the table as primitives (references translucent), contacts
as spheres with an arrow along the outward normal (MuJoCo has no cone
primitive), the hand skeleton as capsules, and wrist frames as RGB arrows.
"""

from __future__ import annotations

import functools
import os
import pathlib
import shutil
import subprocess
import sys

import mujoco
import numpy as np

from wbm.errors import WbmError
from wbm.math import quat_mul, quat_rotate, quat_to_matrix
from wbm.viewer.meshes import decimate_mesh
from wbm.viewer.scene_graph import CONE_HEIGHT, CONTACT_RADIUS, SceneGraph

DEFAULT_MESH_CELL = 0.003  # m, as the browser viewer (software GL pays for every triangle)

BACKENDS = ("egl", "osmesa")
_MJ_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
}
_AXIS_RGBA = np.array([[0.9, 0.1, 0.1, 1.0], [0.1, 0.8, 0.1, 1.0], [0.1, 0.3, 0.95, 1.0]])


class RenderError(WbmError, RuntimeError):
    """No GL backend works, or an output cannot be written."""


def _probe(backend: str) -> str | None:
    """None if `backend` makes a GL context in a fresh interpreter, else its error."""
    code = f"from mujoco.{backend} import GLContext; c = GLContext(16, 16); c.make_current(); c.free()"
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = backend
    try:
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return "timed out"
    return None if out.returncode == 0 else (out.stderr.strip().splitlines() or ["failed"])[-1]


@functools.lru_cache(maxsize=1)
def gl_backend() -> str:
    """The GL backend to render with (see the module docstring); `RenderError` if none works."""
    wanted = os.environ.get("MUJOCO_GL", "").lower().strip()
    errors = {}
    for backend in (wanted,) if wanted in BACKENDS else BACKENDS:
        err = _probe(backend)
        if err is None:
            return backend
        errors[backend] = err
    detail = "; ".join(f"{b}: {e}" for b, e in errors.items())
    raise RenderError(
        f"no offscreen GL backend works ({detail}). Install Mesa's EGL (Debian: apt-get install libegl1 libgl1-mesa-dri) "
        f"or OSMesa (apt-get install libosmesa6) and retry{', or unset MUJOCO_GL' if wanted else ', or set MUJOCO_GL'}; "
        "or use `wbm view` in a browser instead"
    )


def _gl_context(width: int, height: int):
    backend = gl_backend()
    if backend == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    ctx = GLContext(width, height)
    ctx.make_current()
    return ctx


def render_model(graph: SceneGraph, mesh_cell: float = DEFAULT_MESH_CELL):
    """The model the renderer draws with: the floor, light and sky of `wbm.sim.scene`
    plus every mesh of the graph as an asset (simplified with `decimate_mesh`).

    Returns the compiled model and `{geometry key: (mesh id, mesh_pos (3,), mesh_quat (4,))}`:
    MuJoCo moves each mesh into its own frame (centroid, principal axes) by that
    offset, which the renderer composes with the node's pose.
    """
    from wbm.sim.scene import SceneSpec, build_scene

    spec = build_scene(SceneSpec(robot=None), "viewer")
    keys = []
    for layer in graph.layers:
        for track in layer.meshes:
            g = track.geometry
            if g.shape == "mesh" and g.key not in keys:
                verts, faces = decimate_mesh(g.vertices, g.faces, mesh_cell)
                mesh = spec.add_mesh()
                mesh.name = f"m{len(keys)}"
                mesh.uservert = np.asarray(verts, np.float64).ravel().tolist()
                mesh.userface = np.asarray(faces, np.int64).ravel().tolist()
                keys.append(g.key)
    model = spec.compile()
    index = {key: (i, model.mesh_pos[i].copy(), model.mesh_quat[i].copy()) for i, key in enumerate(keys)}
    return model, index


class OffscreenRenderer:
    """Renders frames of a `SceneGraph` to `(H, W, 3)` uint8 images.

    Args:
      graph: what to draw.
      width, height: image size in pixels.
      camera: `(lookat (3,), distance, azimuth deg, elevation deg)`; default frames the scene
        from the front-left (as the browser viewer's initial camera).
      mesh_cell: mesh simplification cell (m), see `meshes.decimate_mesh`; 0 keeps them whole.
      shadows: draw shadows (about half of the render time on a CPU).
    """

    def __init__(
        self, graph: SceneGraph, width: int = 640, height: int = 480, camera=None, mesh_cell: float = DEFAULT_MESH_CELL, shadows: bool = True
    ) -> None:
        self.graph = graph
        self.model, self._mesh_index = render_model(graph, mesh_cell)
        self.model.vis.global_.offwidth = max(int(self.model.vis.global_.offwidth), width)
        self.model.vis.global_.offheight = max(int(self.model.vis.global_.offheight), height)
        # Clip planes and the shadow map scale with the model's extent; a floor-only
        # model is tiny, so the far plane would cut off layers a few metres away.
        lo, hi = graph.bounds()
        self.model.stat.extent = max(float(self.model.stat.extent), float(np.linalg.norm(hi - lo)), 2.0)
        self.model.stat.center[:] = (lo + hi) / 2.0
        self.model.vis.headlight.ambient[:] = 0.35
        self.model.vis.headlight.diffuse[:] = 0.55
        self.width, self.height = width, height
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        n_geoms = sum(len(layer.meshes) + 2 * sum(c.mask.shape[1] for c in layer.contacts) for layer in graph.layers)
        n_geoms += sum(len(s.bones) for layer in graph.layers for s in layer.skeletons)
        n_geoms += sum(3 * f.pos_w.shape[1] for layer in graph.layers for f in layer.frames)
        self._ctx = _gl_context(width, height)
        self.scene = mujoco.MjvScene(self.model, maxgeom=n_geoms + 100)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.mjr = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.mjr)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        lookat, dist, az, el = camera if camera is not None else default_camera(graph)
        self.camera.lookat[:] = lookat
        self.camera.distance, self.camera.azimuth, self.camera.elevation = dist, az, el
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._poses = {}  # per track: (T, 3) positions and (T, 9) matrices of what MuJoCo draws, computed once

    def _track_pose(self, track) -> tuple[np.ndarray, np.ndarray]:
        """`(T, 3)`, `(T, 9)`: a mesh track's pose composed with its render mesh's frame offset."""
        key = id(track)
        if key not in self._poses:
            pos, quat = track.pos_w, track.quat_w
            if track.geometry.shape == "mesh":
                _, mpos, mquat = self._mesh_index[track.geometry.key]
                pos = pos + quat_rotate(quat, mpos)
                quat = quat_mul(quat, np.broadcast_to(mquat, quat.shape))
            self._poses[key] = (pos, quat_to_matrix(quat).reshape(-1, 9))
        return self._poses[key]

    def _add(self, gtype, size, pos, mat, rgba) -> mujoco.MjvGeom:
        scn = self.scene
        if scn.ngeom >= scn.maxgeom:
            raise RenderError(f"scene geom buffer full ({scn.maxgeom})")
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, int(gtype), np.asarray(size, np.float64), np.asarray(pos, np.float64), np.asarray(mat, np.float64).ravel(), np.asarray(rgba, np.float32))
        g.transparent = 1 if rgba[3] < 1.0 else 0
        scn.ngeom += 1
        return g

    def _connector(self, gtype, width: float, a, b, rgba) -> None:
        scn = self.scene
        if scn.ngeom >= scn.maxgeom:
            raise RenderError(f"scene geom buffer full ({scn.maxgeom})")
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, int(gtype), np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(rgba, np.float32))
        mujoco.mjv_connector(g, int(gtype), width, np.asarray(a, np.float64), np.asarray(b, np.float64))
        scn.ngeom += 1

    def render(self, frame: int) -> np.ndarray:
        """Timeline `frame` as an `(H, W, 3)` uint8 image."""
        mujoco.mjv_updateScene(
            self.model, self.data, self.option, None, self.camera, int(mujoco.mjtCatBit.mjCAT_STATIC), self.scene
        )  # the floor (and lights); the model's own robot is not drawn
        for li, lf in enumerate(self.graph.layer_frames(frame)):
            layer = self.graph.layers[li]
            for track in layer.meshes:
                i = min(lf, track.pos_w.shape[0] - 1)
                pos, mat = self._track_pose(track)
                rgba = (*track.rgb, track.opacity)
                geom = track.geometry
                if geom.shape == "mesh":
                    g = self._add(mujoco.mjtGeom.mjGEOM_MESH, (1.0, 1.0, 1.0), pos[i], mat[i], rgba)
                    g.dataid = 2 * self._mesh_index[geom.key][0]
                elif geom.shape in _MJ_TYPES:
                    size = list(geom.size) + [0.0] * (3 - len(geom.size))
                    self._add(_MJ_TYPES[geom.shape], size, pos[i], mat[i], rgba)
            for c in layer.contacts:
                i = min(lf, c.mask.shape[0] - 1)
                for n in np.flatnonzero(c.mask[i]):
                    rgba = (*c.rgb, 1.0)
                    p = c.pos_w[i, n]
                    self._add(mujoco.mjtGeom.mjGEOM_SPHERE, (CONTACT_RADIUS, 0, 0), p, np.eye(3), rgba)
                    self._connector(mujoco.mjtGeom.mjGEOM_ARROW, 0.002, p, p - CONE_HEIGHT * c.normal_w[i, n], rgba)
            for s in layer.skeletons:
                pts = s.points_w[min(lf, s.points_w.shape[0] - 1)]
                for (a, b), rgb in zip(s.bones, s.bone_rgb):
                    self._connector(mujoco.mjtGeom.mjGEOM_CAPSULE, 0.003, pts[a], pts[b], (*rgb, 1.0))
            for f in layer.frames:
                i = min(lf, f.pos_w.shape[0] - 1)
                mats = quat_to_matrix(f.quat_w[i])  # (M, 3, 3)
                for m in range(f.pos_w.shape[1]):
                    if f.visible is not None and not f.visible[i, m]:
                        continue
                    for axis in range(3):
                        tip = f.pos_w[i, m] + f.axes_length * mats[m][:, axis]
                        self._connector(mujoco.mjtGeom.mjGEOM_ARROW, 0.05 * f.axes_length, f.pos_w[i, m], tip, _AXIS_RGBA[axis])
        mujoco.mjr_render(self._rect, self.scene, self.mjr)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self.mjr)
        return np.flipud(rgb)

    def close(self) -> None:
        if self._ctx is not None:
            self.mjr.free()
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> "OffscreenRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def default_camera(graph: SceneGraph) -> tuple[np.ndarray, float, float, float]:
    """`(lookat, distance, azimuth, elevation)` seeing every layer, from the front-left."""
    lo, hi = graph.bounds()
    center = (lo + hi) / 2.0
    extent = float(np.max(hi - lo))
    direction = np.array([1.0, -0.55, 0.5])  # from the scene toward the camera (as in server.py)
    forward = -direction / np.linalg.norm(direction)
    azimuth = float(np.degrees(np.arctan2(forward[1], forward[0])))
    elevation = float(np.degrees(np.arcsin(forward[2])))
    return center, max(1.8, 1.25 * extent), azimuth, elevation


# ---------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------


def _ffmpeg() -> str | None:
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # not installed, or no binary for this platform
        return shutil.which("ffmpeg")


def save_screenshot(
    graph: SceneGraph,
    path: str | os.PathLike,
    frame: int = 0,
    width: int = 1280,
    height: int = 800,
    mesh_cell: float = DEFAULT_MESH_CELL,
    camera=None,
) -> pathlib.Path:
    """Render timeline `frame` to a PNG (atomically), with shadows; `camera` as `OffscreenRenderer`'s."""
    from PIL import Image

    from wbm.fileio import atomic_path

    path = pathlib.Path(path)
    if path.suffix.lower() != ".png":
        raise RenderError(f"{path}: a screenshot is written as .png, got '{path.suffix}'")
    with OffscreenRenderer(graph, width, height, camera=camera, mesh_cell=mesh_cell, shadows=True) as r:
        image = r.render(int(np.clip(frame, 0, graph.num_frames - 1)))
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
    return path


def record(
    graph: SceneGraph,
    path: str | os.PathLike,
    width: int = 640,
    height: int = 480,
    fps: float | None = None,
    mesh_cell: float = DEFAULT_MESH_CELL,
    shadows: bool = False,
    progress=None,
    camera=None,
) -> pathlib.Path:
    """Render the whole timeline to `.gif` (Pillow) or `.mp4` (ffmpeg), atomically.

    Args:
      camera: as `OffscreenRenderer`'s (default: the whole scene from the front-left).
      fps: output frame rate (default: the timeline's, capped at 30 for GIFs);
        the timeline is sampled at this rate in real time.
      shadows: off by default: they double the render time in software GL.
      progress: optional callback `(done, total)`.
    """
    from PIL import Image

    from wbm.fileio import atomic_path

    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise RenderError(f"{path}: --record writes .gif or .mp4, got '{path.suffix}'")
    ffmpeg = _ffmpeg() if suffix == ".mp4" else None
    if suffix == ".mp4" and ffmpeg is None:
        raise RenderError(
            f"{path}: MP4 needs an ffmpeg executable (pip install imageio-ffmpeg, or apt-get install ffmpeg); "
            f"or record a GIF instead: --record {path.with_suffix('.gif')}"
        )
    if suffix == ".mp4":
        width, height = width - width % 2, height - height % 2  # H.264 (yuv420p) wants even sizes
    out_fps = float(fps) if fps else min(graph.fps, 30.0 if suffix == ".gif" else graph.fps)
    duration = (graph.num_frames - 1) / graph.fps
    n_out = int(np.floor(duration * out_fps + 1e-9)) + 1
    frames = [min(int(round(k / out_fps * graph.fps)), graph.num_frames - 1) for k in range(n_out)]
    with OffscreenRenderer(graph, width, height, camera=camera, mesh_cell=mesh_cell, shadows=shadows) as r, atomic_path(path, suffix=suffix) as tmp:
        if suffix == ".gif":
            images = []
            for k, frame in enumerate(frames):
                images.append(Image.fromarray(r.render(frame)).quantize(colors=255, method=Image.Quantize.MEDIANCUT))
                if progress:
                    progress(k + 1, n_out)
            # GIF frame times are whole centiseconds (Pillow truncates): round to the nearest.
            frame_ms = 10 * max(1, int(round(100.0 / out_fps)))
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
        else:
            cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
                   "-r", f"{out_fps:g}", "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4", str(tmp)]  # fmt: skip
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            try:
                for k, frame in enumerate(frames):
                    proc.stdin.write(r.render(frame).tobytes())
                    if progress:
                        progress(k + 1, n_out)
                proc.stdin.close()
                if proc.wait(timeout=120) != 0:
                    raise RenderError(f"{path}: ffmpeg failed: {proc.stderr.read().decode(errors='replace')[-1000:]}")
            finally:
                if proc.poll() is None:
                    proc.kill()
    return path
