"""Viewer pictures: a residual rollout stands on its demo's table; several layers fill the view and
carry their labels in the 3-D scene."""

import dataclasses

import numpy as np

from viewer_files import TABLE_HEIGHT, g1_rollout, write_demo, write_motion, write_rollout
from wbm.viewer.scene_graph import build_scene_graph


def test_a_rollout_naming_its_demo_gets_the_demos_table(tmp_path):
    demo = write_demo(tmp_path / "box.npz")
    rollout = dataclasses.replace(g1_rollout(episodes=1), metadata={"demo": str(demo)})  # as residual rollouts were written
    graph = build_scene_graph([write_rollout(tmp_path / "r.npz", rollout)])
    tops = [m for m in graph.meshes_by_role("table") if m.name.endswith("/table/top")]
    assert len(tops) == 1
    assert abs(tops[0].pos_w[0, 2] - (TABLE_HEIGHT - 0.02)) < 0.03  # the slab's centre just below the top
    no_demo = dataclasses.replace(g1_rollout(episodes=1), metadata={})
    assert not build_scene_graph([write_rollout(tmp_path / "n.npz", no_demo)]).meshes_by_role("table")


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _project(points, position, look_at, fov_deg, aspect):
    """Pinhole projection to normalized screen coordinates: x, y in [-1, 1] across the page."""
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = points - position
    depth = rel @ forward
    tan_v = np.tan(np.radians(fov_deg) / 2)
    return np.stack([(rel @ right) / depth / (tan_v * aspect), (rel @ up) / depth / tan_v], -1)


def test_several_layers_are_framed_close_and_labelled(tmp_path):
    from wbm.viewer.server import CAMERA_FOV_DEG, PANEL_FRACTION, ViewerServer, camera_pose

    paths = [write_motion(tmp_path / f"m{i}.npz", 10) for i in range(5)]
    graph = build_scene_graph(paths)
    aspect = 1.6
    position, look_at = camera_pose(graph, aspect=aspect)
    lo, hi = graph.bounds()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    xy = _project(corners, position, look_at, CAMERA_FOV_DEG, aspect)
    visible_right = 1.0 - 2.0 * PANEL_FRACTION  # viser's panel covers the right of the page
    # Everything is in view, left of the panel ...
    assert xy[:, 0].min() > -1.0 and xy[:, 0].max() < visible_right and np.abs(xy[:, 1]).max() < 1.0, xy
    # ... and the row of robots spans most of the visible width (the old camera left them specks).
    assert (xy[:, 0].max() - xy[:, 0].min()) / (visible_right + 1.0) > 0.7
    viewer = ViewerServer(graph, port=_free_port(), mesh_cell=0.01)
    try:
        labels = viewer.layer_labels
        assert [text for text, _ in labels] == [f"{i}: m{i}.npz" for i in range(5)]
        for (_, pos), layer in zip(labels, graph.layers):
            assert abs(pos[1] - layer.offset_w[1]) < 1e-6 and pos[2] > 1.2  # above each robot's head
    finally:
        viewer.close()
