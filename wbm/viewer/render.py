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

Framing. Without a camera every layer gets its own tile of the picture (a grid
chosen to show the layers largest), seen from the front (as the browser
viewer) and framed on what it shows (robots, hands, objects; the table and the
layer's origin on the floor left out), all at one scale, with its number and
label in the tile's top-left corner. One row of layers 1.5 m apart seen whole
left a Sharpa rollout's hands a few pixels wide. With a camera there is one view
of the whole scene, each layer's label drawn above it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import pathlib
import shutil
import subprocess
import sys

import mujoco
import numpy as np

from wbm.errors import WbmError
from wbm.fileio import atomic_path
from wbm.math import quat_mul, quat_rotate, quat_to_matrix
from wbm.sim.scene import SceneSpec, build_scene
from wbm.viewer.meshes import decimate_mesh
from wbm.viewer.scene_graph import CONE_HEIGHT, CONTACT_RADIUS, VIEW_DIRECTION, SceneGraph

DEFAULT_MESH_CELL = 0.003  # m, as the browser viewer (software GL pays for every triangle)

BACKENDS = ("egl", "osmesa")
_MJ_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
}
_AXIS_RGBA = np.array([[0.9, 0.1, 0.1, 1.0], [0.1, 0.8, 0.1, 1.0], [0.1, 0.3, 0.95, 1.0]])
FRAMED_ROLES = ("robot", "robot_ref", "hand_robot", "object", "object_ref", "footstep")  # mesh roles a tile is framed on
FRAME_PAD = 0.05  # m around a layer's content, plus FRAME_PAD_FRACTION of its size
FRAME_PAD_FRACTION = 0.05
LABEL_FONT = mujoco.mjtFont.mjFONT_NORMAL
LABEL_CLEARANCE = 0.15  # m above a layer's content, where its label stands in a single view (as the browser's)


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


# ---------------------------------------------------------------------------
# Framing
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Tile:
    """One view in the picture.

    Attributes:
      rect: `(left, bottom, width, height)` pixels, OpenGL's origin (bottom-left of the picture).
      layers: indices of the graph's layers drawn in it.
      camera: `(lookat (3,), distance m, azimuth deg, elevation deg)`, MuJoCo's free camera.
      label: drawn in its top-left corner ("" for none).
    """

    rect: tuple[int, int, int, int]
    layers: tuple[int, ...]
    camera: tuple[np.ndarray, float, float, float]
    label: str = ""


def label_text(index: int, layer) -> str:
    """`"1: rollout.npz - episode 1"`, a layer's label in the picture (MuJoCo's fonts have ASCII only)."""
    text = f"{index}: {layer.label}".replace("\u00b7", "-")
    return text.encode("ascii", "replace").decode("ascii")[:99]  # MuJoCo's overlay takes up to 99 characters


def view_angles(direction=VIEW_DIRECTION) -> tuple[float, float]:
    """`(azimuth, elevation)` deg of MuJoCo's free camera looking back along `direction` (content -> camera)."""
    forward = -np.asarray(direction, np.float64) / np.linalg.norm(direction)
    return float(np.degrees(np.arctan2(forward[1], forward[0]))), float(np.degrees(np.arcsin(forward[2])))


def camera_axes(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(forward, up, right)` unit vectors of MuJoCo's free camera (`mjv_updateCamera`): it stands at
    `lookat - distance * forward`."""
    a, e = math.radians(azimuth), math.radians(elevation)
    forward = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    return forward, up, np.cross(forward, up)


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """`(8, 3)` corners of the box `[lo, hi]`."""
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], np.float64)


_GEOMETRY_CORNERS: dict[str, np.ndarray] = {}  # geometry key -> (8, 3) its bounding box corners in its own frame


def _geometry_corners(geometry) -> np.ndarray:
    if geometry.key not in _GEOMETRY_CORNERS:
        v = np.asarray(geometry.vertices, np.float64).reshape(-1, 3)
        _GEOMETRY_CORNERS[geometry.key] = _corners(v.min(axis=0), v.max(axis=0)) if len(v) else np.zeros((8, 3))
    return _GEOMETRY_CORNERS[geometry.key]


def content_bounds(layer) -> tuple[np.ndarray, np.ndarray]:
    """`(lo (3,), hi (3,))` over all frames of what a layer is framed on: its robot, hand and object
    meshes (`FRAMED_ROLES`, each by the corners of its bounding box), hand skeletons and frames, padded by
    `FRAME_PAD` m and `FRAME_PAD_FRACTION` of the size; the table and the layer's origin on the floor are
    left out (a hand-only rollout is framed on the hands), unless nothing else is there."""
    pts = [s.points_w.reshape(-1, 3) for s in layer.skeletons] + [f.pos_w.reshape(-1, 3) for f in layer.frames]
    for m in layer.meshes:
        if m.role in FRAMED_ROLES:  # (T, 1, 3) + (T, 8, 3): the box corners in the world, every frame
            corners = _geometry_corners(m.geometry)[None]
            pts.append((m.pos_w[:, None] + quat_rotate(m.quat_w[:, None], corners)).reshape(-1, 3))
    allp = np.concatenate(pts) if pts else np.zeros((0, 3))
    allp = allp[np.isfinite(allp).all(axis=-1)]
    if not len(allp):  # nothing to frame on: the table and the origin
        allp = np.concatenate([m.pos_w.reshape(-1, 3) for m in layer.meshes] + [layer.offset_w[None]])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = FRAME_PAD + FRAME_PAD_FRACTION * float(np.max(hi - lo))
    return lo - pad, hi + pad


def label_point(layer) -> np.ndarray:
    """`(3,)` where a layer's label stands in a single view: `LABEL_CLEARANCE` above the middle of its content."""
    lo, hi = content_bounds(layer)
    return np.array([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, hi[2] + LABEL_CLEARANCE])


def fit_distance(lo: np.ndarray, hi: np.ndarray, azimuth: float, elevation: float, fovy_deg: float, aspect: float) -> float:
    """The smallest camera distance at which the box `[lo, hi]`, looked at in its centre from
    `(azimuth, elevation)`, fits a view of vertical field of view `fovy_deg` and `aspect` (width / height)."""
    forward, up, right = camera_axes(azimuth, elevation)
    center = (lo + hi) / 2.0
    corners = _corners(lo, hi) - center
    tan_v = math.tan(math.radians(fovy_deg) / 2.0)
    tan_h = tan_v * aspect
    # A corner p (from the centre) lies at depth d + p.forward; it is in view when |p.right| <= tan_h * depth
    # and |p.up| <= tan_v * depth.
    need = np.maximum(np.abs(corners @ right) / tan_h, np.abs(corners @ up) / tan_v) - corners @ forward
    return float(need.max())


def tiles(graph: SceneGraph, width: int, height: int, fovy_deg: float = 45.0, zoom: float = 1.0) -> list[Tile]:
    """One tile per layer, in the grid (columns x rows) that shows the layers largest; each tile looks at its
    layer's `content_bounds` from the front, all from the distance that fits the largest (one scale), `/ zoom`."""
    n = len(graph.layers)
    azimuth, elevation = view_angles()
    boxes = [content_bounds(layer) for layer in graph.layers]
    best = None
    for cols in range(1, n + 1):
        rows = -(-n // cols)
        tile_w, tile_h = width / cols, height / rows
        dist = max(fit_distance(lo, hi, azimuth, elevation, fovy_deg, tile_w / tile_h) for lo, hi in boxes)
        scale = tile_h / dist  # pixels per metre at the content
        if best is None or scale > best[0] * (1.0 + 1e-9):
            best = (scale, cols, rows, dist)
    _, cols, rows, dist = best
    out = []
    for i, (lo, hi) in enumerate(boxes):
        row, col = divmod(i, cols)
        left, right = col * width // cols, (col + 1) * width // cols
        top, bottom = row * height // rows, (row + 1) * height // rows
        camera = ((lo + hi) / 2.0, dist / zoom, azimuth, elevation)
        out.append(Tile((left, height - bottom, right - left, bottom - top), (i,), camera, label_text(i, graph.layers[i])))
    return out


def project(point: np.ndarray, camera, fovy_deg: float, rect: tuple[int, int, int, int]) -> np.ndarray | None:
    """Pixel `(x, y)` (OpenGL's origin, bottom-left) of a world point seen by `camera` in viewport `rect`;
    None behind the camera."""
    lookat, dist, azimuth, elevation = camera
    forward, up, right = camera_axes(azimuth, elevation)
    rel = np.asarray(point, np.float64) - (np.asarray(lookat, np.float64) - dist * forward)
    depth = float(rel @ forward)
    if depth <= 0.0:
        return None
    left, bottom, w, h = rect
    tan_v = math.tan(math.radians(fovy_deg) / 2.0)
    x_ndc, y_ndc = (rel @ right) / (depth * tan_v * w / h), (rel @ up) / (depth * tan_v)
    return np.array([left + (x_ndc + 1.0) * w / 2.0, bottom + (y_ndc + 1.0) * h / 2.0])


class OffscreenRenderer:
    """Renders frames of a `SceneGraph` to `(H, W, 3)` uint8 images.

    Args:
      graph: what to draw.
      width, height: image size in pixels.
      camera: `(lookat (3,), distance, azimuth deg, elevation deg)`: one view of every layer; default
        (None): a tile per layer, each framed on its content (`tiles`).
      zoom: the camera's distance is divided by it (> 1: closer).
      labels: draw each layer's number and label.
      mesh_cell: mesh simplification cell (m), see `meshes.decimate_mesh`; 0 keeps them whole.
      shadows: draw shadows (about half of the render time on a CPU).

    Attributes:
      tiles: the `Tile`s drawn (one, the whole picture, with a camera).
      labels: `(text, point (3,))` of each layer drawn above it in a single view (empty with tiles).
      fovy: the cameras' vertical field of view (deg, MuJoCo's `vis.global_.fovy`).
    """

    def __init__(
        self, graph: SceneGraph, width: int = 640, height: int = 480, camera=None, mesh_cell: float = DEFAULT_MESH_CELL,
        shadows: bool = True, zoom: float = 1.0, labels: bool = True,
    ) -> None:
        if not (math.isfinite(zoom) and zoom > 0.0):
            raise RenderError(f"zoom {zoom}: expected a number > 0 (> 1 moves the camera closer)")
        if camera is not None and not float(camera[1]) > 0.0:
            raise RenderError(f"camera distance {camera[1]}: expected > 0 (m)")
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
        self.fovy = float(self.model.vis.global_.fovy)  # deg, the free camera's vertical field of view
        if camera is None:
            self.tiles = tiles(graph, width, height, self.fovy, zoom)
            self.labels: list[tuple[str, np.ndarray]] = []  # drawn in the tiles' corners
        else:
            lookat, dist, az, el = camera
            single = (np.asarray(lookat, np.float64), float(dist) / zoom, float(az), float(el))
            self.tiles = [Tile((0, 0, width, height), tuple(range(len(graph.layers))), single)]
            self.labels = [(label_text(i, layer), label_point(layer)) for i, layer in enumerate(graph.layers)]
        if not labels:
            self.tiles = [dataclasses.replace(t, label="") for t in self.tiles]
            self.labels = []
        self._set_camera(self.tiles[0].camera)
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

    def _set_camera(self, camera) -> None:
        lookat, dist, az, el = camera
        self.camera.lookat[:] = lookat
        self.camera.distance, self.camera.azimuth, self.camera.elevation = dist, az, el

    def render(self, frame: int) -> np.ndarray:
        """Timeline `frame` as an `(H, W, 3)` uint8 image: every tile, its layers and label."""
        layer_frames = self.graph.layer_frames(frame)
        for tile in self.tiles:
            self._set_camera(tile.camera)
            mujoco.mjv_updateScene(
                self.model, self.data, self.option, None, self.camera, int(mujoco.mjtCatBit.mjCAT_STATIC), self.scene
            )  # the floor (and lights); the model's own robot is not drawn
            for li in tile.layers:
                self._add_layer(self.graph.layers[li], layer_frames[li])
            rect = mujoco.MjrRect(*tile.rect)
            mujoco.mjr_render(rect, self.scene, self.mjr)  # draws (and clears) inside its rect only
            if tile.label:
                mujoco.mjr_overlay(LABEL_FONT, mujoco.mjtGridPos.mjGRID_TOPLEFT, rect, tile.label, "", self.mjr)
        for text, point in self.labels:
            self._draw_label(text, point)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self.mjr)
        return np.flipud(rgb)

    def _draw_label(self, text: str, point: np.ndarray) -> None:
        """`text` centred above `point` of the single view, kept inside the picture (nothing when the point is
        behind the camera or left or right of the view: that layer is not in the picture)."""
        tile = self.tiles[0]
        pixel = project(point, tile.camera, self.fovy, tile.rect)
        if pixel is None or not 0.0 <= pixel[0] <= self.width:
            return
        text_w = sum(int(self.mjr.charWidth[ord(ch)]) for ch in text)
        box_w, box_h = text_w + 16, int(self.mjr.charHeight) + 16  # room for the overlay's margins
        left = int(np.clip(pixel[0] - box_w / 2.0, 0, max(self.width - box_w, 0)))
        bottom = int(np.clip(pixel[1], 0, max(self.height - box_h, 0)))
        rect = mujoco.MjrRect(left, bottom, box_w, box_h)
        mujoco.mjr_overlay(LABEL_FONT, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, rect, text, "", self.mjr)

    def _add_layer(self, layer, lf: int) -> None:
        """The scene geoms of `layer` at its frame `lf`."""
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

    def close(self) -> None:
        if self._ctx is not None:
            self.mjr.free()
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> "OffscreenRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def default_camera(graph: SceneGraph, aspect: float = 1.6, fovy_deg: float = 45.0) -> tuple[np.ndarray, float, float, float]:
    """`(lookat, distance, azimuth, elevation)` of one view, from the front, that fits every layer's
    `content_bounds` in a picture of `aspect` (width / height)."""
    boxes = [content_bounds(layer) for layer in graph.layers]
    lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    azimuth, elevation = view_angles()
    return (lo + hi) / 2.0, fit_distance(lo, hi, azimuth, elevation, fovy_deg, aspect), azimuth, elevation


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
    zoom: float = 1.0,
    labels: bool = True,
) -> pathlib.Path:
    """Render timeline `frame` to a PNG (atomically), with shadows; `camera`, `zoom`, `labels` as `OffscreenRenderer`'s."""
    from PIL import Image

    path = pathlib.Path(path)
    if path.suffix.lower() != ".png":
        raise RenderError(f"{path}: a screenshot is written as .png, got '{path.suffix}'")
    with OffscreenRenderer(graph, width, height, camera, mesh_cell, shadows=True, zoom=zoom, labels=labels) as r:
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
    zoom: float = 1.0,
    labels: bool = True,
) -> pathlib.Path:
    """Render the whole timeline to `.gif` (Pillow) or `.mp4` (ffmpeg), atomically.

    Args:
      camera, zoom, labels: as `OffscreenRenderer`'s (default: a tile per layer, framed on it, labelled).
      fps: output frame rate (default: the timeline's, capped at 30 for GIFs);
        the timeline is sampled at this rate in real time.
      shadows: off by default: they double the render time in software GL.
      progress: optional callback `(done, total)`.
    """
    from PIL import Image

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
    with (
        OffscreenRenderer(graph, width, height, camera, mesh_cell, shadows=shadows, zoom=zoom, labels=labels) as r,
        atomic_path(path, suffix=suffix) as tmp,
    ):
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
