"""The synthetic generator: determinism, geometry-true grasps, phases, and the data/demos files."""

import numpy as np
import pytest

from wbm.demo.format import FINGERTIPS
from wbm.demo.hand_model import adult_hand, curl_pose, keypoints_local
from wbm.demo.synth import human_penetration, synth_demo
from wbm.math import min_jerk

from tests.demo.conftest import DEMO_DIR, TASKS


def test_min_jerk_boundary_conditions():
    u = np.linspace(0, 1, 1001)
    s = min_jerk(u)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    v = np.gradient(s, u)
    a = np.gradient(v, u)
    assert abs(v[0]) < 1e-3 and abs(v[-1]) < 1e-3 and abs(a[1]) < 0.2 and abs(a[-2]) < 0.2
    assert min_jerk(0.5) == pytest.approx(0.5)


def test_hand_model_topology_and_lengths():
    model = adult_hand()
    kp = keypoints_local(curl_pose(0.0), side=1)
    # Open hand: wrist at the origin, fingers along +x, thumb toward +y (right hand).
    assert np.allclose(kp[0], 0)
    hand_length = kp[12, 0]
    assert 0.18 < hand_length < 0.21  # adult wrist-to-middle-tip
    for f in range(1, 5):
        bones = np.linalg.norm(np.diff(kp[1 + 4 * f : 5 + 4 * f], axis=0), axis=1)  # MCP-PIP-DIP-TIP
        np.testing.assert_allclose(bones, model.bone_lengths[f], atol=1e-12)
    assert kp[4, 1] > 0.05
    left = keypoints_local(curl_pose(0.0), side=0)
    np.testing.assert_allclose(left[:, 1], -kp[:, 1])  # mirror image
    # Flexion moves the tips toward the palm side (-z).
    curled = keypoints_local(curl_pose(0.8), side=1)
    assert np.all(curled[list(FINGERTIPS[1:]), 2] < -0.03)


def test_generator_is_deterministic_and_seeded(shipped_demos):
    """A fresh generation equals the shipped file (seed 0); another seed moves the objects."""
    fresh = synth_demo("mug_pick_place", seed=0).demo
    shipped = shipped_demos["mug_pick_place"]
    np.testing.assert_allclose(shipped.keypoints, fresh.keypoints, atol=1e-6)
    np.testing.assert_array_equal(shipped.contact_mask, fresh.contact_mask)
    other = synth_demo("mug_pick_place", seed=1).demo
    assert not np.allclose(other.object_pos, fresh.object_pos)


@pytest.mark.parametrize("task", TASKS)
def test_demos_are_physical(shipped_demos, task):
    d = shipped_demos[task]
    # 3-6 s at 30 fps, small files, objects on the table at the start.
    assert 3.0 <= d.duration <= 6.0 and d.fps == 30
    assert (DEMO_DIR / f"{task}.npz").stat().st_size < 1_000_000
    parts = d.parts()
    from wbm.geometry.distance import hull_vertices
    from wbm.math import transform_point

    for k, p in enumerate(parts):
        lowest = np.asarray(transform_point(d.object_pos[0, k], d.object_quat[0, k], hull_vertices(p, 32)))[:, 2].min()
        if k == 0 or p.name in ("cup", "pitcher"):  # root parts rest on the table
            assert lowest == pytest.approx(d.table_height, abs=2e-3)
    # Finger skin never sinks into an object by more than 1 mm (grasps are solved, not drawn).
    pen = human_penetration(d, frames=np.arange(0, d.num_frames, 2))
    assert pen.max() < 1e-3
    # The motion is smooth: bounded wrist acceleration (min-jerk phases).
    acc = np.diff(d.wrist_pos.astype(np.float64), n=2, axis=0) * d.fps**2
    assert np.abs(acc).max() < 15.0
    # Bone lengths stay constant (rigid kinematic hand).
    bone = np.linalg.norm(d.keypoints[:, :, 8] - d.keypoints[:, :, 7], axis=-1)
    assert np.ptp(bone) < 1e-5
    # Contacts start after and end before the demo ends: approach and retreat phases exist.
    touch = d.contact_mask.any(axis=(1, 2, 3))
    assert not touch[:10].any() and not touch[-10:].any()


def test_tasks_have_their_structure(shipped_demos):
    m = {t: shipped_demos[t].contact_mask.any(axis=(2, 3)) for t in TASKS}  # (T, 2) per hand
    assert m["box_lift"].any(axis=0).all()  # bimanual
    assert not m["mug_pick_place"][:, 0].any() and m["mug_pick_place"][:, 1].any()  # right hand only
    ho = m["bowl_handover"]
    first_l, first_r = np.argmax(ho[:, 0]), np.argmax(ho[:, 1])
    last_r = len(ho) - 1 - np.argmax(ho[::-1, 1])
    assert first_r < first_l < last_r < len(ho) - 1 - np.argmax(ho[::-1, 0])  # right, both, then left
    lid = shipped_demos["lid_open_close"]
    assert lid.articulation.max() == pytest.approx(1.2, abs=1e-3) and lid.articulation[-1, 0] == pytest.approx(0.0, abs=1e-6)
    assert lid.contact_mask[:, 1, 1].any()  # the right hand touches the lid part
    pour = shipped_demos["pour"]
    assert pour.interaction is not None and 10 < pour.interaction.sum() < pour.num_frames // 2
    assert len(pour.objects) == 2


def test_cli_synth_writes_a_loadable_demo(tmp_path):
    from wbm.cli import main
    from wbm.demo.format import load_demo

    main(["data", "synth", "--out", str(tmp_path), "--tasks", "mug_pick_place"])
    d = load_demo(tmp_path / "mug_pick_place.npz")
    assert d.metadata["task"] == "mug_pick_place"
