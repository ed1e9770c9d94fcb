"""`wbm view --screenshot / --record`: MuJoCo's offscreen renderer, no browser."""

import dataclasses

import numpy as np
import pytest
from PIL import Image

from viewer_files import write_demo, write_motion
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
