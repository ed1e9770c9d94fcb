"""The library's walking programs (`wbm.motion.synth.LOCOMOTION_PROGRAMS`): numbered after the coverage block,
footsteps from `wbm.motion.walking`, solved by the IK within the acceptance thresholds."""

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.motion import stepping
from wbm.motion.kinematics import body_poses
from wbm.motion.synth import (
    FAST_PROGRAMS,
    LOCOMOTION_PROGRAMS,
    clip_program,
    generate_clip,
    make_program,
    num_library_clips,
    synth_config,
)


def test_locomotion_clips_come_after_the_coverage_block():
    cfg = synth_config(num_locomotion_clips=4)
    first = cfg.num_clips + cfg.num_table_clips + cfg.num_coverage_clips
    assert num_library_clips(cfg) == first + 4
    assert [clip_program(first + k, cfg) for k in range(4)] == [*LOCOMOTION_PROGRAMS, LOCOMOTION_PROGRAMS[0]]
    assert clip_program(first - 1, cfg) == clip_program(first - 1, synth_config())  # appending renames nothing


def test_walking_programs_travel_and_their_clips_follow_the_footsteps():
    cfg = synth_config(num_clips=0, num_table_clips=0, num_coverage_clips=0, num_locomotion_clips=3)
    rng = np.random.default_rng([0, 0, 0])
    prog = make_program("walk", rng)
    assert prog.footsteps and np.linalg.norm(prog.target_pos[-1].mean(0)[:2] - prog.target_pos[0].mean(0)[:2]) > 1.0
    for index in (0, 2):  # a walk and a pivot (measured: 0.14 / 0.04 cm max wrist error, 6 steps each)
        motion, entry = generate_clip(index, cfg)
        steps = [stepping.Footstep.from_json(d) for d in motion.meta["footsteps"]]
        assert entry["program"] == LOCOMOTION_PROGRAMS[index] and entry["num_footsteps"] == len(steps) >= 4
        assert entry["wrist_pos_err_max_m"] < cfg.accept_pos_m
        feet, _ = body_poses(motion, c.FOOT_BODIES)
        assert stepping.stance_slide(feet, steps, motion.fps).max() < 1e-3
        last = {s.side: s.end for s in steps}
        for side, end in last.items():  # each foot ends where its last step put it
            assert np.linalg.norm(feet[-1, side, :2] - np.array(end[:2])) < 0.01
    assert abs(steps[-1].end[2]) > np.radians(80)  # the last clip is the pivot: it turned (90-180 deg)


def test_the_long_walk_is_the_locomotion_bar_and_only_where_asked_for():
    # The bar's walk (issue 29): 10 s of cruise at ~1 m/s between a start and a stop, longer than the library's 8 s.
    prog = make_program("long_walk", np.random.default_rng([3, 0, 0]))
    centre = prog.target_pos.mean(1)[:, :2]  # (T, 2) between the wrists
    speed = np.linalg.norm(np.diff(centre, axis=0), axis=-1) * prog.fps
    assert 0.85 < np.median(speed[speed > 0.5]) < 1.15 and (speed > 0.85).sum() / prog.fps >= 10.0
    assert speed[:5].max() < 1e-6 and speed[-5:].max() < 0.05  # at rest at both ends
    assert (len(prog.target_pos) - 1) / prog.fps > 12.0 and len(prog.footsteps) >= 16
    cfg = synth_config(
        num_clips=0, num_table_clips=0, num_coverage_clips=0, num_locomotion_clips=3, locomotion_programs=("long_walk", "pivot")
    )
    assert [clip_program(k, cfg) for k in range(3)] == ["long_walk", "pivot", "long_walk"]
    assert "long_walk" not in synth_config().locomotion_programs


def test_the_fast_walk_cruises_faster_than_the_librarys_walks():
    prog = make_program("fast_walk", np.random.default_rng([3, 0, 0]))
    centre = prog.target_pos.mean(1)[:, :2]
    speed = np.linalg.norm(np.diff(centre, axis=0), axis=-1) * prog.fps
    assert 1.05 < speed.max() < 1.45 and (speed > 1.05).sum() / prog.fps >= 2.0  # >= 2 s above the library's 1 m/s
    assert speed[:5].max() < 1e-6 and speed[-5:].max() < 0.05


def test_the_cruise_block_comes_after_the_fast_limb_block():
    cfg = synth_config(num_locomotion_clips=3, num_fast_clips=7, num_cruise_clips=4)
    first = cfg.num_clips + cfg.num_table_clips + cfg.num_coverage_clips + 3 + 7
    assert num_library_clips(cfg) == first + 4
    assert [clip_program(first + k, cfg) for k in range(4)] == ["fast_walk", "long_walk", "fast_walk", "fast_walk"]
    assert clip_program(first - 1, cfg) == FAST_PROGRAMS[0]  # appending renames nothing
    assert synth_config().num_cruise_clips == 0  # the shipped library is what the default config makes


def test_the_shipped_cruise_block_is_the_block_its_index_says_after_the_general_one():
    """data/motions_cruise (issue 29): clips 732.. of the library its index's config makes, after
    data/motions_general's last, each solved within the acceptance, and the three folders load as one library."""
    import json
    import pathlib

    from wbm.motion.loaders import load_motion_set
    from wbm.motion.synth import CRUISE_PROGRAMS, SynthConfig

    index = json.loads(pathlib.Path("data/motions_cruise/index.json").read_text())
    general = json.loads(pathlib.Path("data/motions_general/index.json").read_text())
    config = {k: tuple(v) if isinstance(v, list) else v for k, v in index["config"].items()}
    cfg = SynthConfig(**config)
    assert index["first_clip"] == 732 == general["first_clip"] + general["num_clips"]
    assert index["num_clips"] == cfg.num_cruise_clips == num_library_clips(cfg) - 732
    same_as_general = {k: v for k, v in index["config"].items() if k != "num_cruise_clips"}
    assert same_as_general == general["config"] | {"cruise_programs": list(CRUISE_PROGRAMS)}
    for k, entry in enumerate(index["clips"]):
        assert entry["program"] == clip_program(732 + k, cfg) and entry["name"].startswith(f"{732 + k:04d}_")
        assert entry["wrist_pos_err_max_m"] <= cfg.accept_pos_m
    library = load_motion_set(["data/motions", "data/motions_general", "data/motions_cruise"])
    assert len(library.clips) == 600 + 132 + 36
