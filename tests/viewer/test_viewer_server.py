"""The viser server draws the scene graph's poses and plays the timeline (no browser needed)."""

import socket
import time

import numpy as np
import pytest

from viewer_files import write_demo, write_motion
from wbm.viewer.scene_graph import build_scene_graph
from wbm.viewer.server import ViewerServer


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def viewer(tmp_path):
    graph = build_scene_graph([write_motion(tmp_path / "wave.npz", 30), write_demo(tmp_path / "box.npz", 8)], spacing=1.5)
    v = ViewerServer(graph, port=free_port(), mesh_cell=0.01)
    yield v
    v.close()


def test_frames_put_nodes_where_the_graph_says(viewer):
    graph = viewer.graph
    assert viewer.url.startswith("http://127.0.0.1:")
    # Robot meshes of one geometry are one batched node; every pose comes from its track.
    robot_batches = [b for b in viewer._batches if b.role == "robot"]
    assert len(robot_batches) == 49 and all(len(b.tracks) == 1 for b in robot_batches)
    for frame in (0, 20, 29):
        viewer.show_frame(frame)
        assert viewer.frame == frame and viewer._slider.value == frame
        lf = graph.layer_frames(frame)
        for b in viewer._batches:
            li = 0 if b.tracks[0].name.startswith("/L0/") else 1
            expected = np.stack([t.pos_w[min(lf[li], len(t.pos_w) - 1)] for t in b.tracks])
            np.testing.assert_allclose(b.handle.batched_positions, expected, atol=1e-5)
        # Contact slots in contact are shown (scale 1), the rest hidden (scale 0).
        (pos, quat, scale, cone, points) = viewer._contact_nodes[0]
        mask = graph.layers[1].contacts[0].mask[lf[1]]
        np.testing.assert_array_equal(cone.batched_scales, mask.astype(np.float32))
        assert "frame **%d**" % frame in viewer._counter.content
    viewer.show_frame(10_000)  # clamped
    assert viewer.frame == graph.num_frames - 1
    assert "contacts left" in viewer._metric_md.content


def test_playback_advances_in_real_time_and_loops(viewer):
    viewer.show_frame(0)
    viewer._speed.value = "0.5"
    viewer.set_playing(True)
    assert viewer._play_button.label == "Pause"
    time.sleep(0.5)
    reached = viewer.frame
    viewer.set_playing(False)
    assert viewer._play_button.label == "Play"
    # 0.5 s at half speed and 30 fps is 7.5 frames of the 30 (no wrap yet); a loaded machine may lag but it must move.
    assert 2 <= reached <= 12
    stopped = viewer.frame
    time.sleep(0.2)
    assert viewer.frame == stopped
    # Looping wraps past the end; without loop it stops on the last frame.
    viewer._loop.value = False
    viewer.show_frame(viewer.num_frames - 3)
    viewer._speed.value = "4"
    viewer.set_playing(True)
    deadline = time.time() + 5.0
    while viewer._playing and time.time() < deadline:
        time.sleep(0.02)
    assert not viewer._playing and viewer.frame == viewer.num_frames - 1


def test_the_serving_line_counts_in_words():
    """One layer is "1 layer", not "1 layers"."""
    from wbm.viewer.server import serving_line

    assert serving_line("http://127.0.0.1:8080", 1, 1, 30.0) == "wbm view: http://127.0.0.1:8080  (1 layer, 1 frame at 30 fps; Ctrl-C to stop)"
    assert "(2 layers, 90 frames at 30 fps" in serving_line("http://h", 2, 90, 30.0)


def test_viser_prints_nothing_unless_debug(tmp_path, capsys, monkeypatch):
    """`wbm view --browser-screenshot` (and the viewer) printed viser's banner, a panel with the URL that
    `wbm view` prints itself: viser speaks only with --debug."""
    graph = build_scene_graph([write_motion(tmp_path / "wave.npz", 5)])
    for verbose in (False, True):
        v = ViewerServer(graph, port=free_port(), mesh_cell=0.02, verbose=verbose)
        port = v.url.rsplit(":", 1)[1]
        v.close()
        out = capsys.readouterr()
        if verbose:
            assert "viser" in out.out and port in out.out and "Server stopped" in out.out
        else:
            assert out.out == "" and out.err == ""

    from wbm.cli import main
    from wbm.commands.view import View

    seen = []
    monkeypatch.setattr(View, "run", lambda self: seen.append(self._debug))
    main(["view", str(tmp_path / "wave.npz")])
    main(["view", str(tmp_path / "wave.npz"), "--debug"])
    assert seen == [False, True]  # the CLI hands --debug to the command, which hands it to the server
