# One GPU installment of the G1 tracker (issue: a trained tracker, in installments). Self-contained and resumable:
#   device: bash tools/device/tracker_installment.sh     (carry [".whl", ".g1site"]; MIN minutes of training)
#   here:   python tools/device/ingest_tracker.py <files_at> --gpu NAME   (then commit what it names)
# The run resumes from the committed training state in data/training/tracker/ (policy, optimizer, normalizer,
# sampling curriculum, counters; no env state) and leaves $OUT/tracker_run.tar.gz, refreshed every minute from
# the run's checkpoints (one a minute, --train.checkpoint-minutes 1) and once more after the final checkpoint,
# so a run killed at the limit still hands back its last minute. DRY_RUN=1 (the CPU preflight) shrinks it.
set -u
. tools/device/setup.sh
MIN=${MIN:-7.5}; ENVS=${ENVS:-4096}; ITERS=100000; CKPT_MIN=1; SNAP_S=60
if [ -n "${DRY_RUN:-}" ]; then MIN=2.5; ENVS=2; ITERS=2; CKPT_MIN=0.01; SNAP_S=5; fi
STATE=data/training/tracker
# The library: the shipped clips plus, where the folders are there, the walking and fast-limb blocks appended after
# them (`wbm data motions --first-clip 600 ...`) and the cruise walks after those (`--first-clip 732`). A resume onto
# a grown library carries the committed per-clip sampling state by clip id (wbm/tracker/train.py); the policy,
# optimizer and normalizer continue unchanged.
MOTIONS=${MOTIONS:-data/motions$(for d in data/motions_general data/motions_cruise; do [ -d $d ] && printf ' %s' $d; done)}
latest_iteration() { ls "$1/checkpoints" 2>/dev/null | sed -n 's/^iter_0*\([0-9]\)/\1/p' | sort -n | tail -1; }
# The committed state's policy file is a link to the identical shipped policy (the ingest links them to keep the
# tree small); a link that points outside the copy breaks in runs/, and the device tool may not carry links at all:
# copy dereferenced, and take the shipped policy for a checkpoint that arrived without one. The state's progress is
# gzipped (wbm.tracker.installments.STATE_PROGRESS); the run appends to it unzipped.
copy_state() {  # copy_state DEST
  rm -rf "$1" && mkdir -p "$(dirname "$1")" && cp -rL "$STATE" "$1" 2>/dev/null || cp -r "$STATE" "$1"
  [ ! -f "$1/progress.csv.gz" ] || gunzip -f "$1/progress.csv.gz" || return 1
  for ck in "$1"/checkpoints/*/; do
    [ -f "$ck/policy.safetensors" ] || { rm -f "$ck/policy.safetensors"; cp data/checkpoints/tracker/policy.safetensors "$ck/"; }
  done
}
mkdir -p runs
if [ -n "${DRY_RUN:-}" ]; then
  # A dry run trains fresh (the committed state is at the GPU's env count, which a resume must keep: 2 CPU envs
  # against 4,096 stop it at once), but checks that the committed state copies whole and loads.
  rm -rf runs/tracker
  if [ -d "$STATE/checkpoints" ]; then
    copy_state runs/tracker_state_check && [ -f runs/tracker_state_check/progress.csv ] \
      || { echo "the committed state $STATE did not copy whole (its progress unzipped)"; exit 1; }
    python3 -c "import sys; from wbm.rl.checkpoint import load_checkpoint, read_train_state_tensors as state; c = load_checkpoint(sys.argv[1]); print('committed state loads:', c.path.name, c.env_steps, 'env steps,', len(state(c.path)), 'train-state tensors')" runs/tracker_state_check/checkpoints || exit 1
    rm -rf runs/tracker_state_check
  fi
elif [ "$(latest_iteration runs/tracker)" -gt "$(latest_iteration "$STATE")" ] 2>/dev/null; then
  # A second call on the same warm machine continues the run the first one left here (runs/ is not in the tree).
  echo "continuing the run on this machine at iteration $(latest_iteration runs/tracker) (committed: $(latest_iteration "$STATE"))"
elif [ -d "$STATE/checkpoints" ]; then
  copy_state runs/tracker || { echo "the committed state $STATE did not copy"; exit 1; }
  echo "resuming from $STATE: $(ls $STATE/checkpoints)"
else
  rm -rf runs/tracker
fi
# The device tool hands back no file over 16 MiB: on 2026-12-25 the uncompressed tar of iteration 10,400 (16.9 MB; the
# run's progress.csv 6.1 MB and growing ~0.7 MB a call) stayed on the machine. Gzipped it is 12.6 MB at 11,077 (the
# progress compresses ~5x, the safetensors hardly), growing ~0.15 MB a call; the log says when it no longer fits.
RETURN_LIMIT_BYTES=$((16 * 1024 * 1024))
snapshot() {  # atomic: the tar that comes back is always a whole one
  [ -d runs/tracker/checkpoints ] || return 0
  tar czf "$OUT/tracker_run.tar.gz.tmp" --exclude=curves.png -C runs tracker && mv "$OUT/tracker_run.tar.gz.tmp" "$OUT/tracker_run.tar.gz"
  [ "$(stat -c %s "$OUT/tracker_run.tar.gz")" -le $RETURN_LIMIT_BYTES ] \
    || echo "tracker_run.tar.gz is $(stat -c %s "$OUT/tracker_run.tar.gz") bytes, over the device tool's 16 MiB: it will not come back" >&2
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
