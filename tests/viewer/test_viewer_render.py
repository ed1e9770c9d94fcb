"""`wbm view --screenshot / --record`: MuJoCo's offscreen renderer, no browser."""

import dataclasses

import numpy as np
import pytest
from PIL import Image

from viewer_files import sharpa_rollout, write_demo, write_motion, write_rollout
from wbm.viewer import render
from wbm.viewer.scene_graph import SceneGraph, build_scene_graph


@pytest.fixture(scope="module")
def backend():
    try:
        return render.gl_backend()
    except render.RenderError as e:
        pytest.skip(f"no offscreen GL backend: {e}")


def test_screenshots_show_the_robot_moving(tmp_path, backend):
    graph = build_scene_graph([write_motion(tmp_path / "wave.npz", 30)])
    camera = render.default_camera(graph)
    with render.OffscreenRenderer(graph, 200, 160, camera=camera, mesh_cell=0.008, shadows=False) as r:
        a, b = r.render(0), r.render(15)
    # The same view without the robot: floor and sky only.
    no_robot = SceneGraph(tuple(dataclasses.replace(layer, meshes=()) for layer in graph.layers))
    with render.OffscreenRenderer(no_robot, 200, 160, camera=camera, shadows=False) as r:
        empty = r.render(0)
    assert a.shape == (160, 200, 3) and a.dtype == np.uint8
    robot_pixels = (np.abs(a.astype(int) - empty).max(axis=-1) > 20).sum()
    moved = (np.abs(a.astype(int) - b).max(axis=-1) > 20).sum()
    assert robot_pixels > 1500, f"the robot covers only {robot_pixels} pixels"
    assert moved > 500, f"frames 0 and 15 differ in only {moved} pixels"

    out = render.save_screenshot(graph, tmp_path / "shot.png", frame=15, width=160, height=120, mesh_cell=0.008)
    with Image.open(out) as img:
        assert img.size == (160, 120) and img.format == "PNG"
    with pytest.raises(render.RenderError, match=r"\.png"):
        render.save_screenshot(graph, tmp_path / "shot.jpg")


def test_record_gif_and_mp4(tmp_path, backend):
    graph = build_scene_graph([write_motion(tmp_path / "wave.npz", 6), write_demo(tmp_path / "box.npz", 8)])
    done = []
    out = render.record(graph, tmp_path / "clip.gif", width=96, height=64, fps=15.0, mesh_cell=0.01, progress=lambda k, n: done.append((k, n)))
    # 7 timeline frames at 30 fps = 0.233 s -> frames at 0, 1/15, 2/15, 3/15 s.
    with Image.open(out) as gif:
        assert gif.n_frames == 4 and gif.size == (96, 64)
        assert gif.info["duration"] == 70  # 1/15 s in whole centiseconds
    assert done[-1] == (4, 4)
    if render._ffmpeg() is None:
        with pytest.raises(render.RenderError, match=r"ffmpeg.*--record .*clip\.gif"):
            render.record(graph, tmp_path / "clip.mp4")
        assert not (tmp_path / "clip.mp4").exists()
    else:
        out = render.record(graph, tmp_path / "clip.mp4", width=97, height=64, fps=15.0, mesh_cell=0.01)
        assert out.stat().st_size > 1000
    with pytest.raises(render.RenderError, match=r"\.gif or \.mp4"):
        render.record(graph, tmp_path / "clip.avi")


def test_view_camera_reaches_the_renderer(tmp_path, backend):
    """`wbm view --screenshot --camera X Y Z DIST AZ EL` renders from exactly that camera, not the default."""
    from wbm.commands.view import View

    demo = write_demo(tmp_path / "box.npz", 8)
    graph = build_scene_graph([demo])
    lo, hi = graph.bounds()
    x, y, z = (lo + hi) / 2.0
    camera = (float(x), float(y), float(z), 0.4, 135.0, -30.0)
    View(files=(demo,), screenshot=tmp_path / "close.png", width=120, height=90, camera=camera).run()
    with render.OffscreenRenderer(graph, 120, 90, camera=(np.array(camera[:3]), *camera[3:]), shadows=True) as r:
        expected = r.render(0)
    close = np.asarray(Image.open(tmp_path / "close.png"))
    wide = np.asarray(Image.open(render.save_screenshot(graph, tmp_path / "wide.png", width=120, height=90)))
    assert np.abs(close.astype(int) - expected).max() <= 1
    assert (np.abs(close.astype(int) - wide).max(axis=-1) > 20).mean() > 0.1  # not the default view (22 % of pixels)


def _changed(a, b, threshold=20):
    return np.abs(a.astype(int) - b).max(axis=-1) > threshold  # (H, W) bool


def test_each_layer_carries_its_label_in_its_tile(tmp_path, backend):
    """Several layers rendered offscreen were small unlabelled scenes: each tile now has its layer's
    number and file name in its top-left corner, and the labels change those pixels only."""
    graph = build_scene_graph([write_motion(tmp_path / "a.npz", 5), write_motion(tmp_path / "b.npz", 5)])
    kw = dict(mesh_cell=0.01, shadows=False)
    with render.OffscreenRenderer(graph, 320, 200, labels=True, **kw) as r:
        labelled, tiles = r.render(0), r.tiles
    with render.OffscreenRenderer(graph, 320, 200, labels=False, **kw) as r:
        plain = r.render(0)
    assert [t.label for t in tiles] == ["0: a.npz", "1: b.npz"] and len({t.rect for t in tiles}) == 2
    changed = _changed(labelled, plain)
    corner = np.zeros_like(changed)
    for t in tiles:
        left, bottom, w, h = t.rect
        top = 200 - bottom - h  # image rows run down from the top
        tile = changed[top:top + h, left:left + w]
        rows, cols = np.nonzero(tile)
        assert len(rows) > 100, f"tile {t.label}: only {len(rows)} label pixels"
        assert rows.max() < 45 and cols.max() < 0.8 * w, (rows.max(), cols.max())  # one line of text, top left
        corner[top:top + 45, left:left + w] = True
    assert not (changed & ~corner).any()  # nothing else moved
    labels = [r.label for r in render.tiles(build_scene_graph([write_rollout(tmp_path / "s.npz", sharpa_rollout(2))]), 320, 200)]
    assert labels == ["0: s.npz - episode 0", "1: s.npz - episode 1"]  # ASCII: MuJoCo's fonts have no middle dot


def _pixels(points, camera, fovy_deg, rect, image_height):
    """Image pixels (column, row from the top) of world points seen by MuJoCo's free camera `(lookat, distance,
    azimuth, elevation)` in viewport `rect` (left, bottom, width, height): a pinhole of vertical field `fovy_deg`."""
    lookat, dist, az, el = camera
    a, e = np.radians(az), np.radians(el)
    forward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    up = np.array([-np.sin(e) * np.cos(a), -np.sin(e) * np.sin(a), np.cos(e)])
    right = np.cross(forward, up)
    rel = np.asarray(points) - (np.asarray(lookat) - dist * forward)
    depth = rel @ forward
    tan_v = np.tan(np.radians(fovy_deg) / 2.0)
    left, bottom, w, h = rect
    x = (rel @ right) / depth / (tan_v * w / h)  # -1 .. 1 across the viewport
    y = (rel @ up) / depth / tan_v
    return np.stack([left + (x + 1.0) * w / 2.0, image_height - (bottom + (y + 1.0) * h / 2.0)], axis=-1)


def test_a_hand_only_rollout_is_framed_on_its_hands(tmp_path, backend):
    """A Sharpa rollout of 4 episodes showed four tables and no hands to speak of: each episode's tile now
    looks at its hands, which fill the middle of the tile (their geoms' projections), and the picture has the
    hands where that projection says (the robot's pixels)."""
    graph = build_scene_graph([write_rollout(tmp_path / "s.npz", sharpa_rollout(episodes=4))])
    W, H = 320, 200
    with render.OffscreenRenderer(graph, W, H, mesh_cell=0.01, shadows=False, labels=False) as r:
        shot, tiles, fovy = r.render(0), r.tiles, r.fovy
    assert fovy == 45.0  # MuJoCo's default free-camera field of view
    no_hands = build_scene_graph([write_rollout(tmp_path / "s.npz", sharpa_rollout(episodes=4))])
    no_hands = SceneGraph(tuple(dataclasses.replace(layer, meshes=tuple(m for m in layer.meshes if m.role != "robot"))
                                for layer in no_hands.layers))
    with render.OffscreenRenderer(no_hands, W, H, mesh_cell=0.01, shadows=False, labels=False) as r:
        r.tiles = tiles  # the same cameras
        empty = r.render(0)
    hand_pixels = _changed(shot, empty)
    assert len(tiles) == 4
    for t, layer in zip(tiles, graph.layers):
        left, bottom, w, h = t.rect
        top = H - bottom - h
        points = np.concatenate([m.pos_w[:1] for m in layer.meshes if m.role == "robot"])  # (G, 3) hand geoms at frame 0
        px = _pixels(points, t.camera, fovy, t.rect, H)
        u, v = (px[:, 0] - left) / w, (px[:, 1] - top) / h  # 0 .. 1 across the tile
        assert u.min() > 0.1 and u.max() < 0.9 and v.min() > 0.1 and v.max() < 0.9, (u.min(), u.max(), v.min(), v.max())
        assert u.max() - u.min() > 0.4, "the hands are a speck in their tile"
        rows, cols = np.nonzero(hand_pixels[top:top + h, left:left + w])
        assert len(rows) > 0.05 * w * h
        # The drawn hands lie where the projection puts them (MuJoCo's camera is the one the test models).
        assert abs(cols.mean() / w - u.mean()) < 0.1 and abs(rows.mean() / h - v.mean()) < 0.1


def test_zoom_and_the_offscreen_options_are_checked(tmp_path, backend, capsys):
    from wbm.cli import main

    graph = build_scene_graph([write_motion(tmp_path / "a.npz", 5)])
    with render.OffscreenRenderer(graph, 64, 48, mesh_cell=0.02, shadows=False) as r:
        far = r.tiles[0].camera
    with render.OffscreenRenderer(graph, 64, 48, mesh_cell=0.02, shadows=False, zoom=2.0) as r:
        near = r.tiles[0].camera
    np.testing.assert_allclose(near[0], far[0])
    assert near[1] == pytest.approx(far[1] / 2.0) and near[2:] == far[2:]
    with pytest.raises(render.RenderError, match="zoom -1"):
        render.OffscreenRenderer(graph, 64, 48, zoom=-1.0)
    motion, shot = str(tmp_path / "a.npz"), str(tmp_path / "x.png")
    for args, message in (
        (["--screenshot", shot, "--zoom", "0"], "--zoom 0.0: expected a number > 0"),
        (["--zoom", "2"], "--zoom is an option of --record and --screenshot"),
        (["--no-labels"], "--no-labels is an option of --record and --screenshot"),
        (["--camera", "0", "0", "1", "2", "180", "-20"], "--camera is an option of --record and --screenshot"),
    ):
        with pytest.raises(SystemExit) as e:
            main(["view", motion, *args])
        err = capsys.readouterr().err
        assert e.value.code == 2 and err.strip().startswith(f"wbm view: {message}"), err
    assert not (tmp_path / "x.png").exists()


def test_with_a_camera_each_layer_in_view_is_labelled_above_it(tmp_path, backend):
    """`--camera` gives one view of every layer: the label of a layer in view stands over it (the column of
    its projection), a layer left or right of the view gets none."""
    graph = build_scene_graph([write_motion(tmp_path / "a.npz", 5), write_motion(tmp_path / "b.npz", 5)])
    _, _, az, el = render.default_camera(graph)
    close = (graph.layers[0].offset_w + [0.0, 0.0, 0.8], 1.5, az, el)  # layer 0 only; layer 1 is 1.5 m to its side
    kw = dict(camera=close, mesh_cell=0.01, shadows=False)
    with render.OffscreenRenderer(graph, 320, 200, labels=True, **kw) as r:
        labelled, labels, fovy = r.render(0), r.labels, r.fovy
    with render.OffscreenRenderer(graph, 320, 200, labels=False, **kw) as r:
        plain = r.render(0)
    assert [text for text, _ in labels] == ["0: a.npz", "1: b.npz"]
    (column, _), (beside, _) = [_pixels(p, close, fovy, (0, 0, 320, 200), 200) for _, p in labels]
    assert 0 < column < 320 and not 0 <= beside <= 320
    rows, cols = np.nonzero(_changed(labelled, plain))
    assert len(rows) > 100 and abs(cols.mean() - column) < 10 and cols.max() - cols.min() < 120  # one label, centred
