"""Every `wbm view` output flag through the command itself (`--browser-screenshot` once crashed on an
import of a function that did not exist), and `--frame` outside the timeline."""

import numpy as np
import pytest
from PIL import Image

from viewer_files import write_motion
from wbm.cli import main
from wbm.viewer import render
from wbm.viewer.browser import find_chromium


@pytest.fixture(scope="module")
def backend():
    try:
        return render.gl_backend()
    except render.RenderError as e:
        pytest.skip(f"no offscreen GL backend: {e}")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _lafan_csv(path, num_frames=12):
    """A G1 clip in the LAFAN1 CSV layout: the standing keyframe with the elbows bending."""
    from robots.g1_dex3 import constants as c

    stand = np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.BODY_JOINTS])
    elbows = [c.BODY_JOINTS.index(j) for j in ("left_elbow_joint", "right_elbow_joint")]
    rows = []
    for t in range(num_frames):
        q = stand.copy()
        q[elbows] += 0.1 * t
        rows.append([0.0, 0.0, c.STAND_ROOT_POS[2], 0.0, 0.0, 0.0, 1.0, *q])
    path.write_text("\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    return path


def test_screenshot_and_gif_record_of_a_csv_clip(tmp_path, backend, capsys):
    csv = _lafan_csv(tmp_path / "walk.csv")
    main(["view", str(csv), "--screenshot", str(tmp_path / "shot.png"), "--frame", "11", "--width", "160", "--height", "120", "--mesh-cell", "0.008"])
    with Image.open(tmp_path / "shot.png") as img:
        assert img.size == (160, 120) and img.format == "PNG"
        pixels = np.asarray(img.convert("RGB")).astype(int)
    assert np.abs(pixels - pixels[0, 0]).max(axis=-1).astype(bool).mean() > 0.05  # not a blank picture
    err = capsys.readouterr().err
    assert "layer 0: walk.csv (motion, 12 frames at 30 fps)" in err
    main(["view", str(csv), "--record", str(tmp_path / "clip.gif"), "--width", "96", "--height", "64", "--mesh-cell", "0.01"])
    with Image.open(tmp_path / "clip.gif") as gif:
        assert gif.n_frames == 12 and gif.size == (96, 64)


def test_frame_outside_the_timeline_is_refused(tmp_path, capsys):
    motion = write_motion(tmp_path / "wave.npz", 30)
    with pytest.raises(SystemExit) as e:
        main(["view", str(motion), "--screenshot", str(tmp_path / "x.png"), "--frame", "9999"])
    assert e.value.code == 2
    assert capsys.readouterr().err.strip().endswith("wbm view: --frame 9999: the timeline has frames 0 to 29")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.skipif(find_chromium() is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_browser_screenshot_shows_the_robot(tmp_path):
    motion = write_motion(tmp_path / "wave.npz", 30)
    out = tmp_path / "browser.png"
    main(["view", str(motion), "--browser-screenshot", str(out), "--frame", "15", "--width", "640", "--height", "400",
          "--mesh-cell", "0.008", "--port", str(_free_port())])
    with Image.open(out) as img:
        assert img.size == (640, 400)
        pixels = np.asarray(img.convert("RGB")).astype(int)
    # The 3-D view (left of viser's panel): the light-grey G1 over the white background and grid.
    scene = pixels[100:, :380]
    grey = ((scene.max(axis=-1) - scene.min(axis=-1)) < 20) & (scene.mean(axis=-1) > 120) & (scene.mean(axis=-1) < 225)
    assert grey.sum() > 1500, f"only {grey.sum()} robot-grey pixels"


def test_mp4_record_works_or_says_what_it_needs(tmp_path, backend, capsys):
    """`--record out.mp4` needs an ffmpeg executable: with one it writes the file, without one the
    command ends with one line naming the fix and the GIF alternative (and writes nothing)."""
    motion = write_motion(tmp_path / "wave.npz", 6)
    out = tmp_path / "clip.mp4"
    args = ["view", str(motion), "--record", str(out), "--width", "64", "--height", "48", "--mesh-cell", "0.01"]
    if render._ffmpeg() is not None:
        main(args)
        assert out.stat().st_size > 0
        return
    with pytest.raises(SystemExit) as e:
        main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len([line for line in err if line.startswith("wbm view: ")]) == 1
    assert "needs an ffmpeg executable" in err[-1] and "--record" in err[-1] and str(out.with_suffix(".gif")) in err[-1]
    assert not out.exists()


def test_browser_screenshot_without_chromium_says_so_before_serving(tmp_path, monkeypatch, capsys):
    """Without Chromium `--browser-screenshot` started the viewer (and loaded the files) before saying so."""
    import wbm.viewer.browser as browser
    import wbm.viewer.scene_graph as scene_graph
    import wbm.viewer.server as server

    monkeypatch.setattr(browser, "find_chromium", lambda: None)
    monkeypatch.setattr(scene_graph, "build_scene_graph", lambda *a, **k: pytest.fail("files loaded first"))
    monkeypatch.setattr(server, "ViewerServer", lambda *a, **k: pytest.fail("server started first"))
    with pytest.raises(SystemExit) as e:
        main(["view", str(tmp_path / "any.npz"), "--browser-screenshot", str(tmp_path / "b.png")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("wbm view: no Chromium found") and err.count("\n") == 1, err
