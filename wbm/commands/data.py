"""`wbm data ...`: demos and motions (heavy imports stay inside `run`)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

import tyro

from wbm.terminal import console as make_console, print_table, progress as make_progress

TaskName = Literal["box_lift", "mug_pick_place", "bowl_handover", "lid_open_close", "pour"]
ALL_TASKS: tuple[TaskName, ...] = ("box_lift", "mug_pick_place", "bowl_handover", "lid_open_close", "pour")
DEMOS_DIR = pathlib.Path("runs/demos")  # default outputs go under runs/: the shipped data/ stays as shipped
STATS_DIR = pathlib.Path("runs/stats")


@dataclasses.dataclass(frozen=True)
class Synth:
    """Generate synthetic human demonstrations (kinematic hands over primitive objects)."""

    out: pathlib.Path = pathlib.Path("runs/demos")
    """Folder that receives one `<task>.npz` per task (`--out data/demos` regenerates the shipped demos)."""
    tasks: tuple[TaskName, ...] = ALL_TASKS
    """Tasks to generate."""
    seed: int = 0
    """Seed of the small placement and timing jitter (same seed, same demo)."""
    retarget: tuple[Literal["sharpa", "dex3"], ...] = ()
    """Also retarget each demo to these robot hands (writes `<task>.<robot>_ref.npz` beside it)."""

    def run(self) -> None:
        from rich.console import Console

        from wbm.demo.format import save_demo
        from wbm.demo.synth import synth_demo
        from wbm.fileio import check_output_folder

        check_output_folder(self.out)
        console = Console(soft_wrap=True)
        for task in self.tasks:
            demo = synth_demo(task, self.seed).demo
            path = self.out / f"{task}.npz"
            save_demo(demo, path)
            console.print(f"wrote {path}: {demo.num_frames} frames at {demo.fps:g} fps, {demo.num_parts} parts")
            for robot in self.retarget:
                Retarget(demo=path, robot=robot).run()


@dataclasses.dataclass(frozen=True)
class Retarget:
    """Retarget a demo's hands to a robot (placo QP IK); writes `<demo>.<robot>_ref.npz`."""

    demo: tyro.conf.Positional[pathlib.Path]
    """The demo.npz to retarget."""
    robot: Literal["sharpa", "dex3"] = "sharpa"
    """Robot hands: bimanual Sharpa Wave (5 fingers) or the G1's Dex3 (3 fingers)."""
    contact_placement: bool = False
    """While a hand touches a part, move its targets so the robot's fingertip centroid lands on the human's
    contact centroid, moved along the surface toward the part's centre (`wbm.demo.retarget`, "Contact placement");
    a Dex3 hand whose contacts wrap a part holds it in its wrap pocket instead ("Wrap placement")."""

    def run(self) -> None:
        from rich.console import Console

        from wbm.demo.format import load_demo
        from wbm.demo.retarget import ref_path, retarget_demo, save_hand_ref

        demo = load_demo(self.demo)
        ref = retarget_demo(demo, self.robot, demo_path=str(self.demo), contact_placement=self.contact_placement)
        out = ref_path(self.demo, self.robot)
        save_hand_ref(ref, out)
        err = ref.fingertip_error
        Console(soft_wrap=True).print(
            f"wrote {out}: {ref.joint_pos.shape[0]} frames, fingertip error mean {err.mean() * 1e3:.1f} mm, "
            f"max {err.max() * 1e3:.1f} mm (after the hand-size scale {ref.scale:.3f})"
        )


@dataclasses.dataclass(frozen=True)
class Stats:
    """Validate a demo and print its statistics (saves a PNG histogram of the Ferrari–Canny epsilon), or a
    motion's quality metrics (motion.npz, plan.npz or a G1 motion CSV)."""

    demo: tyro.conf.Positional[pathlib.Path]
    """The demo.npz to read (or a motion.npz, plan.npz, LAFAN1 / BONES-SEED G1 CSV)."""
    png: pathlib.Path | None = None
    """Histogram output of a demo, a .png (default: `runs/stats/<demo name>.stats.png`)."""

    def run(self) -> None:
        import numpy as np
        from rich.table import Table

        from wbm.demo.format import FORMAT, DemoFormatError, load_demo
        from wbm.demo.stats import demo_stats, save_epsilon_histogram
        from wbm.fileio import check_output_file, npz_format

        console = make_console()
        motion_formats = ("wbm.motion", "wbm.plan")
        wanted = "a demo (format wbm.demo), a motion or plan .npz, or a G1 motion CSV"
        if self.demo.suffix.lower() == ".csv" or npz_format(self.demo, (FORMAT, *motion_formats), DemoFormatError, wanted) != FORMAT:
            return self._motion_stats(console)
        png = check_output_file(self.png or STATS_DIR / f"{self.demo.stem}.stats.png", (".png",), "--png")  # before the work
        demo = load_demo(self.demo)
        s = demo_stats(demo)
        table = Table(title=f"{self.demo} (valid {demo.metadata.get('task', '')})")
        table.add_column("statistic")
        table.add_column("value", justify="right")
        table.add_row("frames / fps / duration", f"{s.num_frames} / {s.fps:g} / {s.duration:.2f} s")
        table.add_row("objects / parts", f"{len(demo.objects)} / {', '.join(s.part_names)}")
        for h, name in enumerate(("left", "right")):
            ev = s.contact_events[h]
            table.add_row(f"{name} hand contact events", f"{len(ev)}: " + ", ".join(f"{a}-{b}" for a, b in ev))
            table.add_row(f"{name} hand contact frames", f"{int(s.contact_frames[h])}")
        if len(s.segment_durations):
            table.add_row(
                "contact segments (s)",
                f"{len(s.segment_durations)}: " + ", ".join(f"{d:.2f}" for d in s.segment_durations),
            )
        for k, name in enumerate(s.part_names):
            e = s.epsilon[:, k]
            touched = demo.contact_mask[:, :, k].any(axis=(1, 2))
            et = e[touched] if touched.any() else np.zeros(1)
            table.add_row(
                f"epsilon {name} (contact frames)",
                f"median {np.median(et):.4f}, max {et.max():.4f}, closure {np.mean(et > 0) * 100:.0f} %",
            )
        if demo.interaction is not None:
            table.add_row("interaction frames", f"{int(demo.interaction.sum())}")
        print_table(table, console)
        save_epsilon_histogram(s, png, title=str(demo.metadata.get("task", self.demo.name)))
        console.print(f"wrote {png}")

    def _motion_stats(self, console) -> None:
        from rich.table import Table

        from wbm.motion.loaders import detect_layout, load_motion_any
        from wbm.motion.metrics import motion_summary_rows

        motion = load_motion_any(self.demo)
        table = Table(title=f"{self.demo} (valid G1 motion, {detect_layout(self.demo)})")
        table.add_column("metric")
        table.add_column("value", justify="right")
        for label, value in motion_summary_rows(motion):
            table.add_row(label, value)
        print_table(table, console)


def _import_mano_fn(spec: str | None):
    """`package.module:function` -> the function (a `wbm.demo.datasets.mano.ManoFn`), or None."""
    if spec is None:
        return None
    import importlib

    module, sep, name = spec.partition(":")
    if not sep or not module or not name:
        raise SystemExit(f"--mano-fn {spec!r}: expected 'package.module:function'")
    return getattr(importlib.import_module(module), name)


@dataclasses.dataclass(frozen=True)
class ImportArctic:
    """Convert one ARCTIC sequence (two hands, one articulated object) into a demo.npz."""

    root: tyro.conf.Positional[pathlib.Path]
    """The `arctic_data/data` folder (holding `raw_seqs/` and `meta/`)."""
    subject: str = "s01"
    """Subject folder under `raw_seqs/`."""
    sequence: str = "box_grab_01"
    """Sequence name `<object>_<action>_<nn>`."""
    out: pathlib.Path | None = None
    """Output demo.npz (default `runs/demos/arctic_<subject>_<sequence>.npz`)."""
    fps: float = 30.0
    """Frame rate of the demo (ARCTIC is 30 fps)."""
    processed_dir: pathlib.Path | None = None
    """Folder of `<subject>/<sequence>.npy` processed sequences with world joints (default `<root>/processed_seqs`)."""
    mano_fn: str | None = None
    """`package.module:function` of a ManoFn built from your MANO model, for sequences without processed joints."""
    frames: tuple[int, int] | None = None
    """Source frames `[start, end)` to keep (default all)."""
    box_fit: Literal["aabb", "obb"] = "aabb"
    """Boxes fitted to the two template parts: axis-aligned in the canonical frame, or principal axes."""
    table_height: float | None = None
    """Table top height to record (m, world z)."""
    auto_table: bool = False
    """Record the lowest object point at the first frame as the table height."""

    def run(self) -> None:
        from wbm.demo.datasets import load_arctic_sequence
        from wbm.demo.format import save_demo
        from wbm.fileio import check_output_file

        out = check_output_file(self.out or DEMOS_DIR / f"arctic_{self.subject}_{self.sequence}.npz", (".npz",))
        demo = load_arctic_sequence(
            self.root,
            self.subject,
            self.sequence,
            fps=self.fps,
            processed_dir=self.processed_dir,
            mano_fn=_import_mano_fn(self.mano_fn),
            frames=self.frames,
            box_fit=self.box_fit,
            table_height="auto" if self.auto_table else self.table_height,
        )
        save_demo(demo, out)
        _print_import(out, demo)


@dataclasses.dataclass(frozen=True)
class ImportOakInk2:
    """Convert one OakInk2 sequence, or one primitive segment of it, into a demo.npz."""

    root: tyro.conf.Positional[pathlib.Path]
    """The OakInk2 data folder (holding `anno_preview/`, `object_repair/` or `object_raw/`, `program/`)."""
    sequence: tyro.conf.Positional[str]
    """Sequence key `scene_xx__yyy/zzz` (or its file stem with `++`)."""
    out: pathlib.Path | None = None
    """Output demo.npz (default `runs/demos/oakink2_<sequence stem>[_seg<n>].npz`)."""
    fps: float = 30.0
    """Frame rate of the demo (resampled from the 120 fps MoCap)."""
    segment: int | None = None
    """Index of a primitive segment in `program_info` (keeps its frames and objects)."""
    frames: tuple[int, int] | None = None
    """MoCap frame ids `[start, end)` to keep (instead of --segment)."""
    objects: tuple[str, ...] | None = None
    """Object ids to include (default: the segment's, else the whole scene's)."""
    mano_fn: str | None = None
    """`package.module:function` of a ManoFn built from your MANO model (default: approximate fingers)."""
    up_axis: Literal["y", "z"] = "y"
    """Up axis of the stored world; y is turned z up."""
    box_fit: Literal["aabb", "obb"] = "obb"
    """Boxes fitted to the object meshes: principal axes, or axis-aligned in the mesh frame."""
    table_height: float | None = None
    """Table top height to record (m, world z after turning)."""
    auto_table: bool = False
    """Record the lowest object point at the first frame as the table height."""

    def run(self) -> None:
        from wbm.demo.datasets import load_oakink2_sequence
        from wbm.demo.datasets.oakink2 import seq_token
        from wbm.demo.format import save_demo
        from wbm.fileio import check_output_file

        seg = "" if self.segment is None else f"_seg{self.segment}"
        out = check_output_file(self.out or DEMOS_DIR / f"oakink2_{seq_token(self.sequence)}{seg}.npz", (".npz",))
        demo = load_oakink2_sequence(
            self.root,
            self.sequence,
            fps=self.fps,
            segment=self.segment,
            frames=self.frames,
            objects=self.objects,
            mano_fn=_import_mano_fn(self.mano_fn),
            up_axis=self.up_axis,
            box_fit=self.box_fit,
            table_height="auto" if self.auto_table else self.table_height,
        )
        save_demo(demo, out)
        _print_import(out, demo)


def _print_import(out: pathlib.Path, demo) -> None:
    from rich.console import Console

    touched = demo.contact_mask.any(axis=(2, 3)).sum(axis=0)
    Console(soft_wrap=True).print(
        f"wrote {out}: {demo.num_frames} frames at {demo.fps:g} fps, {len(demo.objects)} object(s), {demo.num_parts} part(s); "
        f"contact frames left {int(touched[0])}, right {int(touched[1])}; keypoints: {demo.metadata.get('keypoints', '')}"
    )


@dataclasses.dataclass(frozen=True)
class Motions:
    """Generate the synthetic G1 motion library (IK-solved standing manipulation programs)."""

    out: pathlib.Path = pathlib.Path("runs/motions")
    """Folder that receives `<index>_<program>.npz` clips and `index.json` (`--out data/motions` regenerates the shipped library)."""
    num_clips: int = 280
    """Clips of the standing programs (they cycle: reach, lift, carry, squat_reach, torso_turn, wave, handover)."""
    num_table_clips: int = 140
    """Clips of the table-top programs, numbered on after them (they cycle: table_lift, table_pick_place, table_pour, table_handover, table_lid)."""
    num_coverage_clips: int = 180
    """Clips of the coverage programs, numbered on after the table-top ones (they cycle: arms_spread, side_reach, overhead, behind_reach, cross_reach, full_reach, crouch_reach, lunge_reach, step, turn)."""
    num_locomotion_clips: int = 0
    """Clips of the walking programs, numbered on after the coverage ones (cycling over --locomotion-programs; issue 32)."""
    locomotion_programs: tuple[Literal["walk", "side_walk", "pivot", "long_walk", "fast_walk"], ...] = (
        "walk", "side_walk", "pivot"
    )
    """The walking programs those clips cycle over (`wbm.motion.synth`; `long_walk`: 10 s at ~1 m/s, `fast_walk`:
    1.1-1.35 m/s, in no block of the shipped library: a set the tracker never trained on is `--num-clips 0 --num-table-clips 0 --num-coverage-clips 0
    --num-locomotion-clips 12 --locomotion-programs long_walk pivot --seed 29`)."""
    num_fast_clips: int = 0
    """Clips of the fast-limb programs, numbered on after the walking ones (they cycle: arm_swing, punch, fast_reach, dance, squat_pump, step_reach; issue 29)."""
    num_cruise_clips: int = 0
    """Clips of the cruise walks, numbered on after the fast-limb ones (they cycle: fast_walk, long_walk, fast_walk;
    issue 29): `data/motions_cruise` is `--num-locomotion-clips 60 --num-fast-clips 72 --num-cruise-clips 36
    --first-clip 732`."""
    first_clip: int = 0
    """Generate only the clips from this index on (named and seeded as in the whole library), e.g. `--first-clip 600`:
    the walking and fast-limb blocks appended after the shipped library, into their own folder."""
    seed: int = 0
    """Seed of the program randomization (same seed, same library)."""
    fps: float = 30.0
    """Frame rate of the clips."""
    workers: int = 2
    """Processes to spread the clips over."""

    def run(self) -> None:
        from wbm.fileio import check_output_folder
        from wbm.motion.synth import generate_library, num_library_clips, synth_config

        check_output_folder(self.out)
        cfg = synth_config(
            num_clips=self.num_clips,
            num_table_clips=self.num_table_clips,
            num_coverage_clips=self.num_coverage_clips,
            num_locomotion_clips=self.num_locomotion_clips,
            locomotion_programs=tuple(self.locomotion_programs),
            num_fast_clips=self.num_fast_clips,
            num_cruise_clips=self.num_cruise_clips,
            seed=self.seed,
            fps=self.fps,
        )
        out = make_console()
        with make_progress(out) as progress:
            task = progress.add_task("solving clips", total=num_library_clips(cfg) - self.first_clip)
            index = generate_library(
                self.out, cfg, workers=self.workers, progress=lambda k, n: progress.update(task, completed=k), first_clip=self.first_clip
            )
        size = sum(p.stat().st_size for p in self.out.glob("*.npz"))
        out.print(
            f"wrote {index['num_clips']} clips ({index['num_frames']} frames, {size / 1e6:.1f} MB) to {self.out} "
            f"in {index['generation_seconds']:.0f} s with {self.workers} workers"
        )


@dataclasses.dataclass(frozen=True)
class ImportMotion:
    """Convert G1 motion clips (LAFAN1 or BONES-SEED CSV, or motion.npz) into motion.npz files, one per clip.

    Every input is read and checked before anything is written. Prints a summary per clip
    (length, root height, foot contact and sliding, joint limits and speeds).
    """

    files: tyro.conf.Positional[tuple[pathlib.Path, ...]]
    """Motion files: LAFAN1 G1 CSVs (no header, 36 columns), BONES-SEED G1 CSVs (`Frame,...` header) or motion.npz."""
    out: pathlib.Path = pathlib.Path("runs/motions_imported")
    """Folder that receives `<file stem>.npz` per input (use it as `--motions` of `wbm eval tracker` or a library)."""
    format: Literal["auto", "lafan1", "bones_seed", "npz"] = "auto"
    """Input layout; auto: a `.npz` is a motion, a CSV starting with a `Frame` header is BONES-SEED, else LAFAN1."""
    fps: float | None = None
    """Resample the clips to this frame rate (default: keep the source rate)."""
    source_fps: float | None = None
    """Frame rate of the CSVs (default: the layout's, LAFAN1 30, BONES-SEED 120)."""

    def run(self) -> None:
        from wbm.fileio import check_output_folder
        from wbm.motion.loaders import LAYOUT_NAMES, import_motions
        from wbm.motion.metrics import motion_summary_rows

        check_output_folder(self.out)
        out = make_console()
        for path, motion, layout in import_motions(self.files, self.out, self.format, self.fps, self.source_fps):
            rows = "; ".join(f"{k} {v}" for k, v in motion_summary_rows(motion))
            out.print(f"wrote {path} (from the {LAYOUT_NAMES[layout]} {motion.meta['source']}): {rows}", markup=False, highlight=False)


def data_group():
    """The `wbm data` command group."""
    return (
        "Demonstrations and motions: generate, import, retarget, validate and summarize demo and motion files.",
        {"synth": Synth, "retarget": Retarget, "stats": Stats, "import-arctic": ImportArctic, "import-oakink2": ImportOakInk2,
         "motions": Motions, "import-motion": ImportMotion},
    )
