"""After a tracker installment on the GPU: keep its training state, ship its policy, evaluate it, log a row.

    python tools/device/ingest_tracker.py <files_at> --gpu "H100 80GB HBM3"

`<files_at>` is the folder the device tool copied `$OUT` into (it holds `tracker_run.tar.gz`, or an older
call's `tracker_run.tar`). Then commit `data/training/tracker`, `data/checkpoints/tracker` and `docs/results.md`
at once: the next installment resumes from the committed state (`tools/device/README.md`).
"""

from __future__ import annotations

import argparse
import datetime
import pathlib
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]


def trained_motions(run_dir: pathlib.Path) -> list[pathlib.Path]:
    """The motion folders a run trained on (its run.json `motions`: one path or a list; relative to the repository,
    as the device script passes them)."""
    import json

    motions = json.loads((run_dir / "run.json").read_text())["motions"]
    return [p if p.is_absolute() else REPO / p for p in map(pathlib.Path, [motions] if isinstance(motions, str) else motions)]


# The device tool returns no file over 16 MiB (its README's limits); the script's tar grows with the run's progress.
RETURN_LIMIT_BYTES = 16 * 2**20
RUN_TARS = ("tracker_run.tar.gz", "tracker_run.tar")  # the script's since 2026-12-25; the earlier calls'


def returned_run_tar(files_at: pathlib.Path) -> pathlib.Path:
    """The run's tar that a device call handed back in `files_at`, after saying how close it came to the limit."""
    from wbm.tracker.installments import InstallmentError

    limit_mib = RETURN_LIMIT_BYTES / 2**20
    for tar in (files_at / name for name in RUN_TARS):
        if tar.is_file():
            print(f"{tar}: {tar.stat().st_size / 2**20:.1f} MiB of the device tool's {limit_mib:.0f} MiB per file")
            return tar
    raise InstallmentError(f"{files_at}: no {' or '.join(RUN_TARS)} (a tar over {limit_mib:.0f} MiB is not handed "
                           "back: see the call's files_left_out)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files_at", type=pathlib.Path, help="the folder holding tracker_run.tar.gz")
    ap.add_argument("--gpu", required=True, help="the card that trained it, as the device tool named it")
    ap.add_argument("--motions", type=pathlib.Path, nargs="+", default=None,
                    help="the library to evaluate on (default: the folders the run trained on, from its run.json)")
    ap.add_argument("--run-dir", type=pathlib.Path, default=REPO / "runs/tracker")
    ap.add_argument("--state-dir", type=pathlib.Path, default=REPO / "data/training/tracker")
    ap.add_argument("--ship", type=pathlib.Path, default=REPO / "data/checkpoints/tracker")
    ap.add_argument("--results", type=pathlib.Path, default=REPO / "docs/results.md")
    ap.add_argument("--clips", type=int, default=None, help="evaluate only the first N held-out clips")
    ap.add_argument("--no-eval", action="store_true", help="skip the MuJoCo C evaluation (the row says so)")
    a = ap.parse_args(argv)

    from wbm.rl.checkpoint import POLICY_FILE, RUN_CHECKPOINTS, latest_checkpoint, read_header
    from wbm.tracker import installments as inst
    from wbm.tracker.train import export_tracker, replot

    run_dir = inst.unpack_run(returned_run_tar(a.files_at), a.run_dir)
    header = read_header(latest_checkpoint(run_dir / RUN_CHECKPOINTS))
    ppo = header["ppo_config"]
    progress = inst.read_progress(run_dir / "progress.csv", int(ppo["num_envs"]) * int(ppo["num_steps"]))
    replot(run_dir)
    export_tracker(run_dir, a.ship)
    inst.save_training_state(run_dir, a.state_dir, shipped_policy=a.ship / POLICY_FILE)
    summary = None
    if not a.no_eval:
        from wbm.tracker.evaluate import evaluate_tracker, summarize

        motions = a.motions or trained_motions(run_dir)
        by_sim = evaluate_tracker(a.ship, motions, REPO / "runs/tracker_eval", ("mujoco_c",), a.clips, write_rollouts=False)
        summary = summarize(by_sim["mujoco_c"])
    number = inst.installments_so_far(a.results) + 1
    row = inst.installment_row(number, datetime.date.today().isoformat(), a.gpu, progress, summary)
    inst.append_installment_row(a.results, row)
    print(f"iteration {progress.iterations}, {progress.env_steps:,} env steps, {progress.train_minutes:.1f} training minutes "
          f"over {progress.installments} installment(s)\n{row}\nnow commit {a.state_dir}, {a.ship} and {a.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
