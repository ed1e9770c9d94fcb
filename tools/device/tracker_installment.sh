# One GPU installment of the G1 tracker (issue: a trained tracker, in installments). Self-contained and resumable:
#   device: bash tools/device/tracker_installment.sh     (carry [".whl", ".g1site"]; MIN minutes of training)
#   here:   python tools/device/ingest_tracker.py <files_at> --gpu NAME   (then commit what it names)
# The run resumes from the committed training state in data/training/tracker/ (policy, optimizer, normalizer,
# sampling curriculum, counters; no env state) and leaves $OUT/tracker_run.tar, refreshed every minute from
# the run's checkpoints (one a minute, --train.checkpoint-minutes 1) and once more after the final checkpoint,
# so a run killed at the limit still hands back its last minute. DRY_RUN=1 (the CPU preflight) shrinks it.
set -u
. tools/device/setup.sh
MIN=${MIN:-7.5}; ENVS=${ENVS:-4096}; ITERS=100000; CKPT_MIN=1; SNAP_S=60
if [ -n "${DRY_RUN:-}" ]; then MIN=2.5; ENVS=2; ITERS=2; CKPT_MIN=0.01; SNAP_S=5; fi
STATE=data/training/tracker
# The library: the shipped clips plus, when the folder is there, the walking and fast-limb blocks appended after
# them (`wbm data motions --first-clip 600 ...`). A resume onto a grown library carries the committed per-clip
# sampling state by clip id (wbm/tracker/train.py); the policy, optimizer and normalizer continue unchanged.
MOTIONS=${MOTIONS:-data/motions$([ -d data/motions_general ] && echo " data/motions_general")}
rm -rf runs/tracker && mkdir -p runs
# A dry run starts fresh: the committed state is at the GPU's env count, which a resume must keep (2 CPU envs
# against 4,096 stop it at once: "cannot resume, the config differs").
if [ -d "$STATE/checkpoints" ] && [ -z "${DRY_RUN:-}" ]; then
  cp -r "$STATE" runs/tracker; echo "resuming from $STATE: $(ls $STATE/checkpoints)"
fi
snapshot() {  # atomic: the tar that comes back is always a whole one
  [ -d runs/tracker/checkpoints ] || return 0
  tar cf "$OUT/tracker_run.tar.tmp" --exclude=curves.png -C runs tracker && mv "$OUT/tracker_run.tar.tmp" "$OUT/tracker_run.tar"
}
( while sleep $SNAP_S; do snapshot; done ) &
SNAP_PID=$!
echo "motions: $MOTIONS"
python3 -m wbm train tracker --motions $MOTIONS --out runs/tracker --ppo.num-envs $ENVS \
    --train.iterations $ITERS --train.checkpoint-minutes $CKPT_MIN --train.keep-checkpoints 1 \
    --max-minutes $MIN --no-progress-bar --jax-cache "${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}" \
    > "$OUT/tracker_train.log" 2>&1
rc=$?
kill $SNAP_PID 2>/dev/null; wait $SNAP_PID 2>/dev/null
snapshot
grep -E "^iter |tracker:|Error|error" "$OUT/tracker_train.log" | tail -15
echo "tracker rc=$rc"
ls -la "$OUT"
exit $rc
