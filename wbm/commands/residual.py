"""`wbm train residual` and `wbm eval residual` (only stdlib/tyro at import; jax and mujoco inside `run`)."""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Annotated, Literal

import tyro

from wbm.residual.config import EVAL_OBJECT_NOISE, ResidualEvalConfig

ContactReward = Literal["cws", "force_closure", "position", "none"]


@dataclasses.dataclass(frozen=True)
class EnvOptions:
    """Simulation options of the residual task."""

    num_envs: int = 2048
    """Parallel envs per run (one run = one contact-reward variant and seed)."""
    solver_iterations: int = 8
    """Newton iterations of the constraint solver (release: 100 / 50; 8 / 8 moves the shipped demos' objects within
    1.1 cm of 100 / 50 at VOC 1, docs/benchmarks.md; 4 or fewer let the palms' squeeze on a box blow up in MuJoCo C)."""
    ls_iterations: int = 8
    """Line-search iterations per solver iteration."""
    hand_table_collision: bool = False
    """Collide the hands with the table (off: the references press into it; +46 candidate pairs)."""
    hand_self_collision: bool = True
    """Sharpa: hand-hand and inter-finger collision pairs (the release keeps hand self-collision on; +89 pairs)."""
    table_collision: Literal["plane", "box"] = "plane"
    """Sharpa: the objects collide with the table as a plane at its top (MJX and MuJoCo C agree) or as the slab
    (MJX's box-box repeats a tilted box's corner contact 4 times; docs/results.md, issue 26)."""
    playback_speed: float = 0.5
    """Sharpa: demo seconds per reference second (the release plays the reference at 0.5x; the G1 plays its plan at 1x)."""


SHARPA_ONLY_ENV_OPTIONS = ("hand_self_collision", "table_collision", "playback_speed")
"""`EnvOptions` that only the Sharpa task reads (the G1 plays its plan at 1x, with its own collision pairs)."""


@dataclasses.dataclass(frozen=True)
class G1TaskOptions:
    """G1 + Dex3 task options beyond the release's recipe (`wbm.residual.g1_config`); unset ones keep the release's.
    What the object terms pay for a lift, measured: docs/results.md, "What pays for a lift"."""

    object_pos: float | None = None
    """Weight of the object position term (release 1)."""
    object_pos_sigma: float | None = None
    """m: its Gaussian kernel (release 0.2)."""
    object_rot: float | None = None
    """Weight of the object orientation term, exp(-angle^2 / 0.4^2) (default 0: the release's G1 has none)."""
    max_object_rot_err: float | None = None
    """rad: an object part this far from its reference orientation ends the episode (release 1.5; 0.70 is the
    evaluation's 40-deg failure)."""
    tracker_command: pathlib.Path | None = None
    """Feed the tracker this command of the plan instead of the plan (`python benchmarks/g1_shaping.py`: body joints
    shaped so that the tracker's wrists land on the plan's); the plan stays the task's target. Saved with the run,
    so `wbm eval residual` uses it too."""

    def overrides(self) -> dict:
        """The `G1ResidualConfig` fields these options set (`weights` a `G1RewardWeights`); bad values exit."""
        from wbm.residual.g1_config import G1RewardWeights

        weights = {k: float(v) for k, v in (("object_pos", self.object_pos), ("object_rot", self.object_rot)) if v is not None}
        out: dict = {"weights": dataclasses.replace(G1RewardWeights(), **weights)} if weights else {}
        for name, value, hi in (("object_pos_sigma", self.object_pos_sigma, math.inf), ("max_object_rot_err", self.max_object_rot_err, math.pi)):
            if value is not None:
                if not 0.0 < value <= hi:
                    raise SystemExit(f"wbm train residual: --g1.{name.replace('_', '-')} {value}, expected in (0, {hi:g}]")
                out[name] = float(value)
        if self.tracker_command is not None:
            if not self.tracker_command.is_file():
                raise SystemExit(f"wbm train residual: --g1.tracker-command {self.tracker_command} is not a file")
            out["tracker_command"] = str(self.tracker_command)
        return out


@dataclasses.dataclass(frozen=True)
class PpoOptions:
    """PPO options (defaults: wbm.rl's BeyondMimic/rsl_rl settings, initial std 0.1 as the release's FlashSAC)."""

    num_steps: int = 24
    """Env steps per env per iteration."""
    num_minibatches: int = 4
    """Minibatches per epoch (must divide num_steps)."""
    num_epochs: int = 5
    """Passes over each rollout."""
    lr: float = 1e-3
    """Initial learning rate (adaptive rule)."""
    entropy_coef: float = 0.005
    """Entropy bonus."""
    hidden: tuple[int, ...] = (512, 256, 128)
    """Hidden widths of the actor and of the critic."""
    init_std: float = 0.1
    """Initial policy standard deviation (raw action units; the release starts at 0.1)."""


# The FlashSacOptions left unset (None) by default: each takes the value of the robot's release recipe
# (`wbm.rl.flashsac_config`: `flashsac_config` Sharpa, `g1_flashsac_config` G1).
RECIPE_OPTIONS = (
    "updates_per_collection", "n_step", "init_std", "max_std", "target_sigma", "action_scale", "replay_obs_dtype",
    "residual_mean_lr_scale",
)


def recipe_network(robot: str):
    """The `FlashSACNetworkConfig` of `robot`'s release recipe (G1: `g1_flashsac_config`, else Sharpa)."""
    from wbm.rl.flashsac_config import flashsac_config, g1_flashsac_config

    return (g1_flashsac_config() if robot == "g1_dex3" else flashsac_config()).network


@dataclasses.dataclass(frozen=True)
class FlashSacOptions:
    """FlashSAC options; unset ones take the release's recipe of the robot (`RECIPE_OPTIONS`: Sharpa / G1)."""

    num_steps: int = 10
    """Collection steps per iteration (one env step of all envs + updates each); one CSV row per iteration."""
    updates_per_collection: int | None = None
    """Gradient updates after each env step of all envs (release: Sharpa 8, G1 4)."""
    batch_size: int = 2048
    """Transitions per update."""
    buffer_capacity: int | Literal["auto"] = "auto"
    """Replay transitions per run. auto: what fits the device's memory (60 % Sharpa, 34 % G1, shared by the
    variants; printed at start), at most the recipe's (Sharpa 4.19M, G1 10M); a number: exactly that, stopping
    at start when it does not fit (each transition ~2 x obs size x 4 B, 2 B in float16; a few thousand on a CPU)."""
    learning_starts: int = 409_600
    """Transitions collected before the first update."""
    n_step: int | None = None
    """n of the n-step return (release: Sharpa 3, G1 7)."""
    lr: float = 3e-4
    """Initial learning rate (cosine to half of it)."""
    actor_width: int = 256
    """Width of the actor's residual stream."""
    critic_width: int = 512
    """Width of each critic's residual stream."""
    init_std: float | None = None
    """Initial policy std before the tanh (release: Sharpa 0.1, G1 0.05)."""
    max_std: float | None = None
    """Largest policy std before the tanh, exp(log_std_max) (release: Sharpa 0.15, G1 exp(-0.30) = 0.74; the
    library's exp(2) = 7.39 lets the Sharpa std run to ~0.8 within the first few hundred updates,
    docs/results.md "The std jump")."""
    residual_mean_lr_scale: float | None = None
    """The residual head's mean gains and biases move at this x lr (release: Sharpa 0.1, G1 1)."""
    target_sigma: float | None = None
    """Per-dimension std of the target entropy (release: Sharpa 0.1, G1 0.07)."""
    action_scale: float | None = None
    """The env receives action_scale x tanh(u) (release: Sharpa 1, its env scales residuals itself; G1 10, the
    G1 task's residuals are per unit of a = 10 tanh(u))."""
    precision: Literal["auto", "fp32", "fp16"] = "auto"
    """fp16 matmuls with a dynamic loss scale on GPUs (auto), fp32 on CPUs."""
    replay_obs_dtype: Literal["auto", "float32", "float16"] | None = None
    """Storage of the replay's observations: float16 halves the buffer (fp16 rounding); auto: float16 on GPUs
    (release: Sharpa float32, G1 float16)."""

    def for_robot(self, robot: str) -> "FlashSacOptions":
        """These options with every unset field taken from `robot`'s recipe."""
        from wbm.rl.flashsac_config import flashsac_config, g1_flashsac_config

        recipe = g1_flashsac_config() if robot == "g1_dex3" else flashsac_config()
        network = {"init_std": recipe.network.init_std, "max_std": math.exp(recipe.network.log_std_max)}
        value = lambda k: network[k] if k in network else getattr(recipe, k)  # noqa: E731
        return dataclasses.replace(self, **{k: value(k) for k in RECIPE_OPTIONS if getattr(self, k) is None})

    def learner_config(self, robot: str, num_envs: int):
        """`(FlashSACConfig, replay sized to the device)` of a `robot` run of `num_envs` envs: these options over
        the robot's recipe (its network, log-std bounds and residual mean multiplier included)."""
        from wbm.residual.train import residual_flashsac_config

        f = self.for_robot(robot)
        capacity, replay_to_device = f.capacity_for_robot(robot)
        learner = residual_flashsac_config(
            num_envs,
            num_steps=f.num_steps,
            updates_per_collection=f.updates_per_collection,
            batch_size=f.batch_size,
            buffer_capacity=capacity,
            learning_starts=f.learning_starts,
            n_step=f.n_step,
            lr=f.lr,
            lr_min=0.5 * f.lr,
            target_sigma=f.target_sigma,
            action_scale=f.action_scale,
            precision=f.precision,
            replay_obs_dtype=f.replay_obs_dtype,
            residual_mean_lr_scale=f.residual_mean_lr_scale,
            # the robot recipe's network (its log-std bounds) with these widths and initial and largest std
            network=dataclasses.replace(
                recipe_network(robot), actor_width=f.actor_width, critic_width=f.critic_width,
                init_std=f.init_std, log_std_max=math.log(f.max_std),
            ),
        )
        return learner, replay_to_device

    def capacity_for_robot(self, robot: str) -> tuple[int, bool]:
        """(transitions per run, whether the run sizes them to the device with this as the cap)."""
        from wbm.rl.flashsac_config import flashsac_config, g1_flashsac_config

        if self.buffer_capacity != "auto":
            return int(self.buffer_capacity), False
        return (g1_flashsac_config() if robot == "g1_dex3" else flashsac_config()).buffer_capacity, True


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
    robot: Literal["sharpa", "g1_dex3"] = "sharpa"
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
    env: EnvOptions = dataclasses.field(default_factory=EnvOptions)
    g1: G1TaskOptions = dataclasses.field(default_factory=G1TaskOptions)
    algo: Literal["flashsac", "ppo"] = "flashsac"
    """Learner: FlashSAC (the release's) or PPO (the baseline)."""
    flashsac: FlashSacOptions = dataclasses.field(default_factory=FlashSacOptions)
    ppo: PpoOptions = dataclasses.field(default_factory=PpoOptions)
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

    def _g1_tracker(self) -> pathlib.Path:
        from wbm.residual.g1_config import DEFAULT_TRACKER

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
        if self.robot == "g1_dex3":  # options of the Sharpa task: an error, not silently ignored
            given = [f"--env.{f.replace('_', '-')}" for f in SHARPA_ONLY_ENV_OPTIONS
                     if getattr(self.env, f) != getattr(EnvOptions(), f)]
            if given:
                raise SystemExit(f"wbm train residual --robot g1_dex3: {', '.join(given)} set(s) the Sharpa task; "
                                 f"the G1 task has no such option (leave it out)")
            g1_overrides = self.g1.overrides()
        elif self.g1 != G1TaskOptions():
            raise SystemExit("wbm train residual: --g1.* options set the G1 task; add --robot g1_dex3 or leave them out")
        import jax  # noqa: F401  (after argument checks: keeps `--help` fast)

        from wbm.tracker.train import enable_compile_cache

        enable_compile_cache(self.jax_cache)

        from wbm.residual.config import CONTACT_VARIANTS, sharpa_residual_config
        from wbm.residual.train import RunConfig, residual_ppo_config, train_variants, variant_grid
        from wbm.rl.config import NetworkConfig

        names = [self.contact_reward] if self.variants is None else [v.strip() for v in self.variants.split(",") if v.strip()]
        bad = [n for n in names if n not in CONTACT_VARIANTS]
        if bad or not names:
            raise SystemExit(f"wbm train residual: --variants {self.variants!r}: expected a comma-separated subset of {CONTACT_VARIANTS}")
        physics = dict(
            iterations=self.env.solver_iterations,
            ls_iterations=self.env.ls_iterations,
            hand_table_collision=self.env.hand_table_collision,
        )
        if self.robot == "g1_dex3":
            from wbm.residual.g1_config import g1_residual_config

            tracker = self._g1_tracker()  # before planning: a missing tracker fails at once
            task = g1_residual_config(
                str(self.demo), str(self._g1_plan()), names[0], tracker=str(tracker), **physics, **g1_overrides
            )
        else:
            task = sharpa_residual_config(
                str(self.demo), names[0], hand_self_collision=self.env.hand_self_collision,
                playback_speed=self.env.playback_speed, table_collision=self.env.table_collision, **physics,
            )
        replay_to_device = False  # FlashSAC with --flashsac.buffer-capacity auto
        if self.algo == "ppo":
            p = self.ppo
            learner = residual_ppo_config(
                self.env.num_envs,
                p.num_steps,
                num_minibatches=p.num_minibatches,
                num_epochs=p.num_epochs,
                lr=p.lr,
                entropy_coef=p.entropy_coef,
                network=NetworkConfig(actor_hidden=tuple(p.hidden), critic_hidden=tuple(p.hidden), init_std=p.init_std),
            )
        else:
            learner, replay_to_device = self.flashsac.learner_config(self.robot, self.env.num_envs)
        if self.max_minutes is None and self.total_env_steps is None and self.iterations is None:
            raise SystemExit("wbm train residual: give --max-minutes, --total-env-steps or --iterations")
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
            replay_to_device=replay_to_device,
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
