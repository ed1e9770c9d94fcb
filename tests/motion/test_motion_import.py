"""`wbm data import-motion`, `wbm data stats` on motion files, and libraries that lack their index."""

import json
import math
import pathlib
import shutil

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.cli import main
from wbm.motion.format import MotionFormatError, load_motion
from wbm.motion.loaders import import_motions, load_motion_library

MOTIONS = pathlib.Path(__file__).resolve().parents[2] / "data" / "motions"
STAND = np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.BODY_JOINTS])


def _lafan(path, num_frames=31):
    rows = []
    for t in range(num_frames):
        yaw = 0.02 * t
        rows.append([0.01 * t, 0.0, c.STAND_ROOT_POS[2], 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2), *(STAND + 0.003 * t)])
    path.write_text("\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    return path


def _bones(path, num_frames=13):
    cols = ["Frame", "root_translateX", "root_translateY", "root_translateZ", "root_rotateX", "root_rotateY", "root_rotateZ"]
    cols += [j + "_dof" for j in c.BODY_JOINTS]
    lines = [",".join(cols)]
    for t in range(num_frames):
        lines.append(",".join(f"{v:.4f}" for v in [t, 0.0, 0.0, 100 * c.STAND_ROOT_POS[2], 0.0, 0.0, 2.0 * t, *np.degrees(STAND + 0.01 * t)]))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_import_motion_converts_both_csv_layouts_and_resamples(tmp_path, capsys):
    lafan, bones = _lafan(tmp_path / "walk.csv"), _bones(tmp_path / "seed.csv")
    main(["data", "import-motion", str(lafan), str(bones), "--out", str(tmp_path / "lib"), "--fps", "60"])
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 2 and out[0].startswith(f"wrote {tmp_path / 'lib' / 'walk.npz'} (from the LAFAN1 G1 CSV")
    assert "BONES-SEED G1 CSV" in out[1] and "joint limit violations" in out[1]
    walk = load_motion(tmp_path / "lib" / "walk.npz")
    # 31 frames at 30 fps = 1 s -> 61 frames at 60 fps; x moves 1 cm per source frame.
    assert walk.fps == 60.0 and walk.num_frames == 61 and walk.meta["layout"] == "lafan1"
    np.testing.assert_allclose(walk.root_pos[::2, 0], 0.01 * np.arange(31), atol=1e-6)
    np.testing.assert_allclose(walk.root_pos[1, 0], 0.005, atol=1e-6)
    seed = load_motion(tmp_path / "lib" / "seed.npz")
    # 13 frames at 120 fps = 0.1 s -> 7 frames at 60 fps; yaw 2 deg per source frame.
    assert seed.num_frames == 7 and seed.meta["layout"] == "bones_seed"
    yaw = 2 * np.arctan2(seed.root_quat[:, 3], seed.root_quat[:, 0])
    np.testing.assert_allclose(np.degrees(yaw), 4.0 * np.arange(7), atol=1e-3)
    assert (tmp_path / "lib" / "walk.npz").stat().st_mode & 0o044 == 0o044


def test_import_motion_writes_nothing_unless_every_input_loads(tmp_path):
    good = _lafan(tmp_path / "good.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3\n")
    with pytest.raises(MotionFormatError, match="bad.csv: has 3 columns"):
        import_motions([good, bad], tmp_path / "lib")
    assert not (tmp_path / "lib").exists()
    with pytest.raises(MotionFormatError, match="several inputs would write the same clip"):
        import_motions([good, tmp_path / "sub" / "good.csv"], tmp_path / "lib")
    assert not (tmp_path / "lib").exists()


def test_a_forced_layout_that_does_not_fit_is_named(tmp_path):
    with pytest.raises(MotionFormatError, match="header row starting with 'Frame'"):
        import_motions([_bones(tmp_path / "seed.csv")], tmp_path / "lib", layout="lafan1")
    assert not (tmp_path / "lib").exists()


def test_data_stats_reports_motion_metrics_for_motion_files(tmp_path, capsys):
    csv = _lafan(tmp_path / "walk.csv")
    main(["data", "stats", str(csv)])
    out = capsys.readouterr().out
    assert "(valid G1 motion, lafan1)" in out and "| frames / fps / duration | 31 / 30 / 1.00 s |" in out
    assert "| joint limit violations | 0 % of frames |" in out and "wrist_pos" not in out
    main(["data", "stats", str(MOTIONS / "0000_reach.npz")])
    assert "(valid G1 motion, npz)" in capsys.readouterr().out


def test_an_unfinished_library_is_refused(tmp_path):
    """What an interrupted `wbm data motions` leaves (its marker, no index) is refused; an index that lists
    missing clips too; clips copied into a folder of one's own are a library."""
    from wbm.motion.loaders import INCOMPLETE_MARKER

    lib = tmp_path / "lib"
    lib.mkdir()
    for name in ("0000_reach.npz", "0001_lift.npz"):
        shutil.copy(MOTIONS / name, lib / name)
    assert len(load_motion_library(lib)) == 2
    (lib / INCOMPLETE_MARKER).write_text("")
    with pytest.raises(MotionFormatError, match=r"a `wbm data motions` run that did not finish"):
        load_motion_library(lib)
    (lib / INCOMPLETE_MARKER).unlink()
    index = {"format": "wbm.motion_library", "clips": [{"file": "0000_reach.npz"}, {"file": "0001_lift.npz"}, {"file": "0002_carry.npz"}]}
    (lib / "index.json").write_text(json.dumps(index))
    with pytest.raises(MotionFormatError, match=r"lists 3 clips, 1 of them missing \(e.g. 0002_carry.npz\)"):
        load_motion_library(lib)
    index["clips"] = index["clips"][:2]
    (lib / "index.json").write_text(json.dumps(index))
    assert len(load_motion_library(lib)) == 2


def test_a_users_clips_are_a_whole_motion_set(tmp_path):
    """`wbm eval tracker --motions` on a user's clip: the set keeps every clip (the held-out split alone
    would be empty for this one, which ended in 'the motion library subset is empty')."""
    from wbm.motion.loaders import load_motion_set

    clip = _lafan(tmp_path / "my_walk.csv")
    folder = tmp_path / "lib"
    folder.mkdir()
    _bones(folder / "seed.csv")
    lib = load_motion_set([clip, folder], fps=50.0)
    assert lib.names == ("my_walk", "seed") and all(m.fps == 50.0 for m in lib.clips)
    assert len(load_motion_set(clip).test()) == 0  # my_walk is not in the held-out split
    with pytest.raises(MotionFormatError, match=r"several motion files are named \['my_walk'\]"):
        load_motion_set([clip, clip])


def test_eval_tracker_evaluates_given_motions_whole_unless_held_out(tmp_path, monkeypatch):
    import wbm.tracker.evaluate as ev

    calls = []
    monkeypatch.setattr(ev, "evaluate_tracker", lambda *a, **k: calls.append((a, k)) or {})
    monkeypatch.setattr(ev, "markdown_table", lambda *a: "")
    clip = _lafan(tmp_path / "my_walk.csv")
    main(["eval", "tracker", "ckpt", "--motions", str(clip), "--out", str(tmp_path / "e"), "--jax-cache", "None"])
    main(["eval", "tracker", "ckpt", "--motions", str(clip), "--held-out", "--out", str(tmp_path / "e"), "--jax-cache", "None"])
    main(["eval", "tracker", "ckpt", "--out", str(tmp_path / "e"), "--jax-cache", "None"])
    (a0, k0), (a1, k1), (a2, k2) = calls
    assert a0[1] == (clip,) and k0["held_out"] is False
    assert a1[1] == (clip,) and k1["held_out"] is True
    assert str(a2[1]) == "data/motions" and k2["held_out"] is True  # the default: the library's held-out split


def test_the_tracker_trains_on_the_library_and_a_users_imported_clips_mixed(tmp_path):
    """`wbm train tracker --motions LIB USER`: the CLI takes several folders, and the training table (what
    `train_tracker` builds, `training_table`) holds the library's train clips and the user's imported LAFAN1
    and BONES-SEED clips (those the held-out split keeps for training), each whole; the run record names both
    folders; a clip name found in two of them is an error that names it."""
    import tyro

    from wbm.cli import _as_union, command_tree
    from wbm.motion.loaders import is_held_out
    from wbm.tracker.config import TrackerConfig, tracker_env_config
    from wbm.tracker.train import _run_record, training_table

    lib = tmp_path / "lib"
    lib.mkdir()
    for name in ("0003_squat_reach", "0004_torso_turn"):
        shutil.copy(MOTIONS / f"{name}.npz", lib / f"{name}.npz")
    user = tmp_path / "user"
    names = [n for n in (f"walk_{i:02d}" for i in range(40)) if not is_held_out(n, 0.1)][:2]
    main(["data", "import-motion", str(_lafan(tmp_path / f"{names[0]}.csv", 61)), str(_bones(tmp_path / f"{names[1]}.csv", 31)),
          "--out", str(user)])

    cmd = tyro.cli(_as_union(command_tree()), args=["train", "tracker", "--motions", str(lib), str(user)],
                   config=(tyro.conf.OmitSubcommandPrefixes,))
    assert cmd.motions == (lib, user)
    env = tracker_env_config()
    library, table = training_table(cmd.motions, env)
    assert set(names) <= set(table.clip_names)
    assert {n for n in ("0003_squat_reach", "0004_torso_turn") if not is_held_out(n, env.held_out_fraction)} <= set(table.clip_names)
    assert len(library) == 4
    own = library.clips[library.names.index(names[0])]
    assert own.num_frames == round(60 / 30 * env.fps) + 1  # 61 frames at 30 fps, resampled to the task's rate, whole
    record = _run_record(TrackerConfig(), cmd.motions, table.fingerprint(), table.clip_names)
    assert record["motions"] == [str(lib), str(user)]

    shutil.copy(user / f"{names[0]}.npz", lib / f"{names[0]}.npz")
    with pytest.raises(MotionFormatError, match=names[0]):
        training_table(cmd.motions, env)
