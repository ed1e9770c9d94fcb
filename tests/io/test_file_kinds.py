"""Every loader reads a file's `format` field first and names what it got and what it wanted."""

import pathlib

import numpy as np
import pytest

from wbm.demo.format import DemoFormatError, load_demo
from wbm.demo.retarget import HandRefError, load_hand_ref
from wbm.fileio import npz_format
from wbm.motion.format import MotionFormatError, load_motion
from wbm.motion.plan import PlanFormatError, load_plan
from wbm.sim.rollout import RolloutFormatError, load_rollout
from wbm.viewer.scene_graph import ViewerInputError, build_scene_graph

REPO = pathlib.Path(__file__).resolve().parents[2]
DEMO = REPO / "data" / "demos" / "box_lift.npz"
HAND_REF = REPO / "data" / "demos" / "box_lift.dex3_ref.npz"
MOTION = REPO / "data" / "motions" / "0000_reach.npz"


def test_a_hand_reference_passed_as_a_demo_is_named_as_such():
    with pytest.raises(DemoFormatError) as e:
        load_demo(HAND_REF)
    msg = str(e.value)
    assert msg == f"{HAND_REF}: this is a hand reference (format wbm.hand_ref), not a demo (format wbm.demo)"


@pytest.mark.parametrize(
    "loader, error, path, got, wanted",
    [
        (load_hand_ref, HandRefError, DEMO, "a demo (format wbm.demo)", "a hand reference"),
        (load_motion, MotionFormatError, DEMO, "a demo (format wbm.demo)", "a G1 motion (format wbm.motion) or a plan"),
        (load_plan, PlanFormatError, MOTION, "a G1 motion (format wbm.motion)", "a plan (format wbm.plan)"),
        (load_rollout, RolloutFormatError, HAND_REF, "a hand reference (format wbm.hand_ref)", "a rollout"),
    ],
)
def test_each_loader_names_the_kind_it_got_and_wanted(loader, error, path, got, wanted):
    with pytest.raises(error) as e:
        loader(path)
    assert f"{path}: this is {got}, not {wanted}" in str(e.value)


def test_folders_text_and_csv_files_are_named_not_unpickled(tmp_path):
    with pytest.raises(DemoFormatError, match=r": is a folder, not a demo"):
        load_demo(tmp_path)
    csv = tmp_path / "clip.csv"
    csv.write_text("0,0,0.8\n")
    with pytest.raises(DemoFormatError, match=r"clip.csv: a CSV .*wbm data import-motion.*, not a demo"):
        load_demo(csv)
    with pytest.raises(DemoFormatError, match=r"README.md: a text file, not a demo") as e:
        load_demo(REPO / "README.md")
    assert "pickle" not in str(e.value)


def test_the_viewer_lists_the_kinds_it_reads_and_never_mentions_pickles(tmp_path):
    for path in (REPO / "README.md", REPO / "pyproject.toml"):
        with pytest.raises(ViewerInputError) as e:
            build_scene_graph([path])
        msg = str(e.value)
        assert "pickle" not in msg.lower()
        for kind in ("demo", "hand reference", "motion", "plan", "rollout", "G1 motion CSV"):
            assert kind in msg, msg


def test_npz_format_reads_only_the_format_field(tmp_path):
    p = tmp_path / "m.npz"
    np.savez(p, format=np.asarray("wbm.motion"), big=np.zeros(10))
    assert npz_format(p, ("wbm.demo", "wbm.motion")) == "wbm.motion"
    np.savez(p, format=np.asarray(["wbm.motion"]))  # not a 0-d string
    with pytest.raises(ValueError, match="field 'format' is"):
        npz_format(p, "wbm.motion")


def test_an_empty_npz_says_empty_file_as_an_empty_csv_does(tmp_path):
    """0 bytes is "empty file" whatever the suffix (it said "not an npz file" for an .npz)."""
    from wbm.motion.loaders import load_motion_any

    empty = tmp_path / "clip.npz"
    empty.write_bytes(b"")
    with pytest.raises(DemoFormatError) as e:
        load_demo(empty)
    assert str(e.value) == f"{empty}: empty file, not a demo (format wbm.demo)"
    csv = tmp_path / "clip.csv"
    csv.write_text("")
    with pytest.raises(MotionFormatError, match="empty file"):
        load_motion_any(csv)
