"""`wbm train residual` and `wbm eval residual` (stdlib, tyro and the light configs at import; jax and
mujoco inside `run`).

`wbm train residual` takes the libraries' configs as its option groups, as `wbm train tracker` does:
`--sharpa.*` (`SharpaResidualConfig`), `--g1.*` (`G1ResidualConfig`), `--flashsac.*` (`FlashSACConfig`) and
`--ppo.*` (`PPOConfig`); their defaults are the libraries'. The FlashSAC defaults are the chosen robot's
release recipe (`wbm.residual.learners.flashsac_recipe`): the CLI reads `--robot` first and starts from
`TrainResidual.for_robot(robot)`, so an option left out takes the robot's recipe and one given wins. A group
that does not apply (the other robot's task, the learner not chosen by `--algo`) set on the line is an error
naming its options.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import typing
from typing import Annotated, Literal

import tyro

from wbm.errors import UsageError
from wbm.residual.config import (
    CONTACT_TERMS,
    CONTACT_VARIANTS,
    EVAL_OBJECT_NOISE,
    ResidualEvalConfig,
    SharpaResidualConfig,
    sharpa_residual_config,
)
from wbm.residual.g1_config import DEFAULT_TRACKER, G1ResidualConfig, g1_residual_config
from wbm.residual.learners import flashsac_recipe, residual_ppo_config
from wbm.rl.config import PPOConfig
from wbm.rl.flashsac_config import FlashSACConfig

ContactReward = Literal["cws", "force_closure", "position", "none"]
Robot = Literal["sharpa", "g1_dex3"]


@dataclasses.dataclass(frozen=True)
class SharpaTask(SharpaResidualConfig):
    """The Sharpa task (`wbm.residual.config.SharpaResidualConfig`, its defaults); the demo and the contact
    reward are the command's `--demo` and `--contact-reward`/`--variants`."""

    demo: tyro.conf.Suppress[str] = ""
    contact_reward: tyro.conf.Suppress[str] = "cws"


@dataclasses.dataclass(frozen=True)
class G1Task(G1ResidualConfig):
    """The G1 + Dex3 task (`wbm.residual.g1_config.G1ResidualConfig`, the release's recipe). What the object
    terms pay for a lift, measured: docs/results.md, "What pays for a lift". The demo, plan, tracker and
    contact reward are the command's `--demo`, `--plan`, `--tracker` and `--contact-reward`/`--variants`."""

    demo: tyro.conf.Suppress[str] = ""
    plan: tyro.conf.Suppress[str] = ""
    tracker: tyro.conf.Suppress[str] = DEFAULT_TRACKER
    contact_reward: tyro.conf.Suppress[str] = "cws"


COMMAND_TASK_FIELDS = ("demo", "plan", "tracker", "contact_reward")
"""Task fields the command sets from its own options (hidden in `--sharpa.*` / `--g1.*`)."""


def task_fields(options: SharpaTask | G1Task) -> dict:
    """The library task fields of `options` but those the command sets itself (`COMMAND_TASK_FIELDS`)."""
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options) if f.name not in COMMAND_TASK_FIELDS}


def changed_fields(value, default, prefix: str) -> list[str]:
    """The options (`--prefix.field`, nested dataclasses walked) where `value` differs from `default`."""
    out = []
    for f in dataclasses.fields(default):
        a, b = getattr(value, f.name), getattr(default, f.name)
        name = f"{prefix}.{f.name.replace('_', '-')}"
        if dataclasses.is_dataclass(b) and type(a) is type(b):
            out += changed_fields(a, b, name)
        elif a != b:
            out.append(name)
    return out


def robot_in_argv(argv: list[str]) -> Robot | None:
    """The value of `--robot` on a command line (the last one wins, as argparse's), or None."""
    robot = None
    for i, arg in enumerate(argv):
        if arg == "--robot" and i + 1 < len(argv):
            robot = argv[i + 1]
        elif arg.startswith("--robot="):
            robot = arg.split("=", 1)[1]
    return robot if robot in typing.get_args(Robot) else None


@dataclasses.dataclass(frozen=True)
class TrainResidual:
    """Train residual policies on a demo; several contact-reward variants x seeds train side by side in one program.

    Writes one run folder per variant and seed (`<out>/<variant>_s<seed>/`: progress.csv, curves.png,
    checkpoints/iter_*) and `<out>/results.json` / `results.md`. Resumable: run the same command again.
    """

    demo: pathlib.Path | None = None
    """The demo.npz (its `<demo>.sharpa_ref.npz`, or for the G1 its `<demo>.dex3_ref.npz`, must be beside it);
    required unless --plot-only."""
    out: pathlib.Path = pathlib.Path("runs/residual")
    """Output folder of the whole job."""
    robot: Robot = "sharpa"
    """Robot: the bimanual Sharpa, or the G1 + Dex3 whole body (a residual on the frozen tracker following the
    demo's plan)."""
    plan: pathlib.Path | None = None
    """G1: the demo's plan.npz (`wbm plan DEMO`); default: plan it now with the shipped inpainting model
    (written to `<out>/plan.npz`, reused when the job resumes)."""
    tracker: pathlib.Path | None = None
    """G1: the frozen tracker checkpoint (a checkpoint, its root or a tracker run folder); default: the shipped
    one at data/checkpoints/tracker."""
    contact_reward: ContactReward = "cws"
    """Contact reward of a single-variant run."""
    variants: str | None = None
    """Comma-separated contact rewards trained side by side (e.g. "cws,position,none"); overrides --contact-reward."""
    seeds: int = 1
    """Seeds per variant (seed, seed + 1, ...)."""
    seed: int = 0
    """First seed."""
    sharpa: SharpaTask = dataclasses.field(default_factory=SharpaTask)
    """The Sharpa task (`--robot sharpa`): physics, rewards, terminations (`wbm.residual.config`)."""
    g1: G1Task = dataclasses.field(default_factory=G1Task)
    """The G1 + Dex3 task (`--robot g1_dex3`; `wbm.residual.g1_config`)."""
    algo: Literal["flashsac", "ppo"] = "flashsac"
    """Learner: FlashSAC (the release's) or PPO (the baseline)."""
    flashsac: FlashSACConfig = dataclasses.field(default_factory=lambda: flashsac_recipe("sharpa"))
    """FlashSAC (`--algo flashsac`): the robot's release recipe (Sharpa: 8 updates per collection, n-step 3,
    std 0.1 to at most 0.15, target sigma 0.1, action scale 1; G1: 4, 7, 0.05 to 0.74, 0.07, 10); the run's
    length is the command's (`--iterations`, `--max-minutes`), not `--flashsac.num-iterations`."""
    ppo: PPOConfig = dataclasses.field(default_factory=residual_ppo_config)
    """PPO (`--algo ppo`): `wbm.rl`'s BeyondMimic/rsl_rl settings with initial std 0.1, as the release's FlashSAC."""
    replay_to_device: bool = True
    """FlashSAC: size each run's replay buffer to the device's memory (60 % Sharpa, 34 % G1, shared by the
    variants; printed at start) with `--flashsac.buffer-capacity` as the cap (the recipe's: Sharpa 4.19M, G1
    10M). Off: exactly `--flashsac.buffer-capacity`, stopping at start when it does not fit (each transition
    ~2 x obs size x 4 B, 2 B in float16)."""
    max_minutes: float | None = None
    """Wall-clock budget of this invocation, compile and final evaluation included; the VOC schedule is scaled
    to the env steps that fit."""
    total_env_steps: int | None = None
    """Fixed length: env steps per run (instead of a budget)."""
    iterations: int | None = None
    """Fixed length in learner iterations (instead of a budget)."""
    reserve_seconds: float = 60.0
    """Seconds of the budget kept for the final evaluation and checkpoint."""
    checkpoint_minutes: float = 2.0
    """Checkpoint interval."""
    eval_minutes: float | None = None
    """Periodic evaluation interval (MJX, VOC 0, from frame 0); default: only at the end."""
    eval_episodes: int = 16
    """Evaluation episodes per run."""
    eval_steps: int | None = None
    """Cap on evaluation episode length (control steps); default: the whole reference (a capped rollout
    has not reached the end, so it cannot count as a success)."""
    eval_object_noise: float = EVAL_OBJECT_NOISE
    """m: uniform x/y offset of the objects at the start of each evaluation episode (1 cm: the episodes differ;
    0: the release's protocol, where the deterministic episodes repeat one rollout)."""
    final_eval: bool = True
    """Evaluate at the end (results.json)."""
    resume: bool = True
    """Continue from the runs' latest checkpoints in --out when they exist."""
    plot_only: bool = False
    """Only redraw curves.png of every run under --out from its progress.csv, then exit."""
    bundle_dir: pathlib.Path | None = None
    """Also pack the results, logs and final policies into a few flat files here, to copy off a remote machine:
    `<out name>_results.json/.md` and `<out name>_partN.tar` (< 15 MiB each)."""
    jax_cache: pathlib.Path | None = pathlib.Path(".cache/jax")
    """Persistent XLA compilation cache: a resumed run on the same machine loads its programs instead of
    compiling them again; None: off."""
    recipe: tyro.conf.Suppress[Robot] = "sharpa"
    """The robot whose recipe the defaults of `flashsac` are (`for_robot`); must be `robot`."""

    @classmethod
    def for_robot(cls, robot: Robot, **fields) -> "TrainResidual":
        """The command for `robot` with its recipe's defaults, `fields` set (a given `flashsac` config replaces
        the recipe's whole; the CLI starts from this)."""
        fields.setdefault("flashsac", flashsac_recipe(robot))
        return cls(robot=robot, recipe=robot, **fields)

    @classmethod
    def cli_default(cls, argv: list[str]) -> "TrainResidual":
        """The defaults of the command line `argv`: those of the robot it names (`wbm.cli` asks)."""
        return cls.for_robot(robot_in_argv(argv) or "sharpa")

    def check_options(self) -> None:
        """An option of a group that does not apply to this robot or learner is an error naming it."""
        if self.recipe != self.robot:
            raise UsageError(
                f"TrainResidual(robot={self.robot!r}) holds the {self.recipe} FlashSAC recipe; build it with "
                f"TrainResidual.for_robot({self.robot!r}, ...)"
            )
        unused = [("g1", self.g1, G1Task()) if self.robot == "sharpa" else ("sharpa", self.sharpa, SharpaTask())]
        unused.append(("ppo", self.ppo, residual_ppo_config()) if self.algo == "flashsac" else ("flashsac", self.flashsac, flashsac_recipe(self.robot)))
        for prefix, value, default in unused:
            given = changed_fields(value, default, f"--{prefix}")
            if given:
                why = f"--robot {self.robot}" if prefix in ("g1", "sharpa") else f"--algo {self.algo}"
                raise UsageError(f"{', '.join(given)}: not used with {why} (leave {'it' if len(given) == 1 else 'them'} out)")
        task = self.g1 if self.robot == "g1_dex3" else self.sharpa
        prefix = "g1" if self.robot == "g1_dex3" else "sharpa"
        contact = [f"--{prefix}.weights.{k.replace('_', '-')}" for k in CONTACT_TERMS
                   if getattr(task.weights, k) != getattr(type(task)().weights, k)]
        if contact:
            raise UsageError(f"{', '.join(contact)}: the contact weights are those of --contact-reward / --variants (leave them out)")
        learner = self.flashsac if self.algo == "flashsac" else self.ppo
        default_iterations = (flashsac_recipe(self.robot) if self.algo == "flashsac" else residual_ppo_config()).num_iterations
        if learner.num_iterations != default_iterations:
            raise UsageError(
                f"--{self.algo}.num-iterations {learner.num_iterations}: a residual run's length is --iterations, "
                "--total-env-steps or --max-minutes; leave it out"
            )
        if self.robot == "g1_dex3":
            for name, hi in (("object_pos_sigma", math.inf), ("max_object_rot_err", math.pi)):
                value = getattr(self.g1, name)
                if not 0.0 < value <= hi:
                    raise UsageError(f"--g1.{name.replace('_', '-')} {value}, expected in (0, {hi:g}]")
            if self.g1.tracker_command is not None and not pathlib.Path(self.g1.tracker_command).is_file():
                raise UsageError(f"--g1.tracker-command {self.g1.tracker_command} is not a file")

    def task_config(self, contact_reward: str, plan: str = "", tracker: str = DEFAULT_TRACKER):
        """The library's task config of these options (`SharpaResidualConfig` or `G1ResidualConfig`; the G1's
        with `plan` and `tracker`)."""
        if self.robot == "g1_dex3":
            return g1_residual_config(str(self.demo), plan, contact_reward, tracker=tracker, **task_fields(self.g1))
        return sharpa_residual_config(str(self.demo), contact_reward, **task_fields(self.sharpa))

    def _g1_tracker(self) -> pathlib.Path:
        path = self.tracker or pathlib.Path(DEFAULT_TRACKER)
        if not path.exists():
            where = "--tracker" if self.tracker else f"the shipped tracker ({DEFAULT_TRACKER})"
            raise SystemExit(
                f"wbm train residual --robot g1_dex3: {where} does not exist ({path}). The G1 residual runs on a "
                "trained whole-body tracker: train one with `wbm train tracker` (a GPU run) and pass its run folder "
                "with --tracker RUN, or copy a tracker checkpoint to data/checkpoints/tracker."
            )
        return path

    def _g1_plan(self) -> pathlib.Path:
        if self.plan is not None:
            if not self.plan.is_file():
                raise SystemExit(f"wbm train residual: --plan {self.plan} is not a file")
            return self.plan
        from wbm.motion.plan import file_sha256, load_plan, save_plan

        path = self.out / "plan.npz"
        if path.is_file() and load_plan(path).demo_sha256 == file_sha256(self.demo):
            print(f"using the plan of this job: {path}", flush=True)
            return path
        from wbm.inpaint.planner import plan_from_demo

        print(f"planning {self.demo} with the shipped inpainting model -> {path}", flush=True)
        self.out.mkdir(parents=True, exist_ok=True)
        return save_plan(path, plan_from_demo(self.demo))

    def run(self) -> None:
        if self.plot_only:
            from wbm.residual.train import plot_csv, plot_variants

            csvs = sorted(self.out.glob("*/progress.csv"))
            if not csvs:
                raise SystemExit(f"wbm train residual --plot-only: no */progress.csv under {self.out}")
            for c in csvs:
                print(f"wrote {plot_csv(c)}")
            if len(csvs) > 1:  # the variants side by side: one line per run in each panel
                print(f"wrote {plot_variants(csvs, self.out / 'curves.png')}")
            return
        if self.demo is None:
            raise SystemExit("wbm train residual: --demo DEMO.npz is required")
        if not self.demo.is_file():
            raise SystemExit(f"wbm train residual: --demo {self.demo} is not a file")
        if self.seeds < 1:
            raise SystemExit(f"wbm train residual: --seeds {self.seeds}, expected >= 1")
        self.check_options()
        names = [self.contact_reward] if self.variants is None else [v.strip() for v in self.variants.split(",") if v.strip()]
        bad = [n for n in names if n not in CONTACT_VARIANTS]
        if bad or not names:
            raise SystemExit(f"wbm train residual: --variants {self.variants!r}: expected a comma-separated subset of {CONTACT_VARIANTS}")
        if self.max_minutes is None and self.total_env_steps is None and self.iterations is None:
            raise SystemExit("wbm train residual: give --max-minutes, --total-env-steps or --iterations")
        import jax  # noqa: F401  (after argument checks: keeps `--help` fast)

        from wbm.residual.train import RunConfig, train_variants, variant_grid
        from wbm.tracker.train import enable_compile_cache, hoist_closed_over_constants

        enable_compile_cache(self.jax_cache)
        hoist_closed_over_constants()
        if self.robot == "g1_dex3":
            tracker = self._g1_tracker()  # before planning: a missing tracker fails at once
            task = self.task_config(names[0], plan=str(self._g1_plan()), tracker=str(tracker))
        else:
            task = self.task_config(names[0])
        learner = self.flashsac if self.algo == "flashsac" else self.ppo
        run = RunConfig(
            task=task,
            learner=learner,
            variants=variant_grid(names, range(self.seed, self.seed + self.seeds)),
            out=str(self.out),
            max_minutes=self.max_minutes,
            total_env_steps=self.total_env_steps,
            max_iterations=self.iterations,
            reserve_s=self.reserve_seconds,
            checkpoint_minutes=self.checkpoint_minutes,
            eval_minutes=self.eval_minutes,
            eval_episodes=self.eval_episodes,
            eval_steps=self.eval_steps,
            eval_object_noise=self.eval_object_noise,
            final_eval=self.final_eval,
            resume=self.resume,
            replay_to_device=self.replay_to_device and self.algo == "flashsac",
        )
        try:
            train_variants(run)
        except ValueError as e:  # config and file errors name the field; no traceback needed
            raise SystemExit(f"wbm train residual: {e}") from None
        except KeyboardInterrupt:  # train_variants said what it kept (a checkpoint, or nothing)
            raise SystemExit(130) from None
        if self.bundle_dir is not None:
            from wbm.residual.train import export_bundle

            for path in export_bundle(self.out, self.bundle_dir):
                print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB)", flush=True)


@dataclasses.dataclass(frozen=True)
class EvalResidual:
    """Evaluate a residual checkpoint: completion ratio, task success (paper sec. 5), ADD-AUC, SP-SR, MP-SR, JPE, RPE, MPPE, and a rollout file.

    Writes `<out>/rollout.npz` (play it with `wbm view`: the robot and objects beside their reference),
    `<out>/summary.json` and `<out>/summary.md`.
    """

    checkpoint: tyro.conf.Positional[pathlib.Path]
    """A checkpoint folder (iter_*), a run folder (its latest checkpoint), or a run's checkpoints/ folder."""
    eval: Annotated[ResidualEvalConfig, tyro.conf.OmitArgPrefixes] = dataclasses.field(default_factory=ResidualEvalConfig)
    """How to evaluate (`--sim`, `--episodes`, ...: the library's config, `wbm.residual.config`)."""
    demo: pathlib.Path | None = None
    """Use this demo file instead of the one recorded in the checkpoint (e.g. another checkout)."""
    out: pathlib.Path | None = None
    """Output folder (default: `<run>/eval_<sim>`); checked before any episode runs."""

    def run(self) -> None:
        if self.eval.episodes < 1:
            raise SystemExit(f"wbm eval residual: --episodes {self.eval.episodes}, expected >= 1")
        from wbm.residual.evaluate import evaluate_checkpoint

        try:
            evaluate_checkpoint(self.checkpoint, self.eval, demo=self.demo, out=self.out)
        except (ValueError, OSError) as e:
            raise SystemExit(f"wbm eval residual: {e}") from None
