# The tracker installment and the inpainting training in one GPU call (a start is scarce; the two share the
# GPU): the wheels are installed once, the inpainting run (torch, ~6 min) goes in the background and the
# tracker (JAX, MIN minutes) in the foreground, with JAX's preallocation capped so torch has room.
#   device: bash tools/device/tracker_and_inpaint.sh     (carry [".whl", ".g1site"], timeout_s 590)
#   here:   as each script's header says (ingest_tracker.py; copy inpaint_ckpt/* to data/checkpoints/inpaint).
set -u
. tools/device/setup.sh
export WBM_SITE_READY=1
MIN=${INPAINT_MIN:-5.5} bash tools/device/inpaint_installment.sh > "$OUT/inpaint_call.log" 2>&1 &
INPAINT_PID=$!
XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.6} bash tools/device/tracker_installment.sh
rc=$?
wait $INPAINT_PID
irc=$?
tail -8 "$OUT/inpaint_call.log"
echo "tracker rc=$rc inpaint rc=$irc"
[ $rc -eq 0 ] && [ $irc -eq 0 ]
