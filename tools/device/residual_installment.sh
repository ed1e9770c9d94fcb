# One GPU installment of a residual's contact-reward ablation on one demo: the variants side by side in
# one compiled program, FlashSAC with the robot's release recipe (the options `wbm train residual` leaves
# unset take it).
#   ROBOT=sharpa (default): the paper's comparison cws vs position vs none on the retargeted hand motion.
#   ROBOT=g1_dex3: the whole-body residual on the shipped frozen tracker (data/checkpoints/tracker), cws vs
#     none; the plan is the committed data/plans/$DEMO.plan.npz (`wbm plan data/demos/$DEMO.npz`: the hybrid
#     planner needs placo, which the GPU image lacks).
#   TASK_ARGS: more `wbm train residual` options for every variant, e.g. the G1's object lever (docs/results.md,
#     "What pays for a lift"): TASK_ARGS="--g1.weights.object-pos 10 --g1.object-pos-sigma 0.1 --g1.weights.object-rot 5 --g1.max-object-rot-err 0.70",
#     or the shaped tracker command with the tracker it was shaped on:
#     TASK_ARGS="--tracker data/checkpoints/tracker_2026-12-21 --g1.tracker-command data/plans/box_lift.command.npz".
#   device: [ROBOT=g1_dex3] DEMO=box_lift bash tools/device/residual_installment.sh
#           (carry [".whl"], and ".g1site" for the G1; MIN minutes; timeout_s 590)
#   here:   for t in <files_at>/${DEMO}_part*.tar; do tar xf $t -C runs/<residual|residual_g1>/$DEMO; done
#           wbm train residual --out runs/<...>/$DEMO --plot-only; wbm eval residual runs/<...>/$DEMO/cws_s0
# Resumable on the same warm machine (runs/ stays between calls); across sessions it starts over: a
# FlashSAC training state at the recipe's widths (two 512-wide critics, their targets, Adam moments) is
# ~150 MB per variant, over what a call can carry. What comes back: the bundle (results, CSVs, curves and
# each run's policy, < 15 MiB a part) refreshed at the end; the log residual_${ROBOT}_${DEMO}.log.
set -u
. tools/device/setup.sh
ROBOT=${ROBOT:-sharpa}; DEMO=${DEMO:-box_lift}; MIN=${MIN:-7.4}; ENVS=${ENVS:-2048}
case "$ROBOT" in
  sharpa)
    VARIANTS=${VARIANTS:-cws,position,none}; RUNS=runs/residual/$DEMO; ROBOT_ARGS=()
    # 2,048 envs; each variant's buffer sized to the device (--replay-to-device, the default: 60 %
    # of what JAX sees shared by the variants, printed at start): 3 x 1,339,392 transitions (11.9 GiB each, fp32
    # observations and next observations, 551 + 602 floats) on an H100 (JAX sees 59.4 GiB), ~3 x 2.35M on an
    # H200; the recipe's 4.19M would need 3 x 37.2 GiB.
    EXTRA=(--eval-episodes 32)
    DRY=(--flashsac.buffer-capacity 2000 --no-replay-to-device) ;;
  g1_dex3)
    VARIANTS=${VARIANTS:-cws,none}; RUNS=runs/residual_g1/$DEMO
    ROBOT_ARGS=(--robot g1_dex3 --plan data/plans/$DEMO.plan.npz)
    # The G1 task and FlashSAC recipe of the release (action scale 10, std 0.05, n-step 7: the options left
    # unset). fp16 observations (578 + 599 floats), buffers sized to the device (auto: 34 % for the G1, whose
    # envs and tracker take more; 2 x 2.4M of the 534 + 555-float task = 20.5 GiB ran on an H100, 2 x 3M did
    # not): ~2 x 2.2M on an H100 (10.1 GiB each). The recipe's 10M is 46.1 GiB a variant, and a 7-minute call
    # fills far less.
    EXTRA=(--flashsac.replay-obs-dtype float16 --eval-episodes 32)
    DRY=(--flashsac.num-steps 4 --flashsac.buffer-capacity 2000 --no-replay-to-device --flashsac.network.actor-width 16 --flashsac.network.critic-width 16) ;;
  *) echo "residual_installment: ROBOT must be sharpa or g1_dex3, not '$ROBOT'" >&2; exit 2 ;;
esac
if [ -n "${DRY_RUN:-}" ]; then
  # 45: at load ~10 on the 2-core CPU the dry compile took 19.3 min (Sharpa: 1 of 2 iterations in MIN=20) and
  # over 18.8 min (G1: no iteration in MIN=20), 2026-12-23; the fixed 2 iterations end the run sooner.
  MIN=45; ENVS=2
  EXTRA=(--iterations 2 "${DRY[@]}" --flashsac.learning-starts 16 --flashsac.batch-size 32 --eval-episodes 2 --eval-steps 4)
fi
read -r -a TASK <<< "${TASK_ARGS:-}"
LOG="$OUT/residual_${ROBOT}_$DEMO.log"
python3 -m wbm train residual "${ROBOT_ARGS[@]}" "${TASK[@]}" --demo data/demos/$DEMO.npz --out "$RUNS" --variants $VARIANTS \
    --flashsac.num-envs $ENVS --max-minutes $MIN --reserve-seconds 70 "${EXTRA[@]}" --bundle-dir "$OUT" \
    --jax-cache "${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}" > "$LOG" 2>&1
rc=$?
tail -25 "$LOG"
echo "residual rc=$rc"
ls -la "$OUT"
exit $rc
