# One GPU installment of the G1 + Dex3 whole-body residual on the shipped frozen tracker
# (data/checkpoints/tracker) for one demo: contact-reward variants side by side in one compiled program,
# FlashSAC with the release's G1 recipe (the options `wbm train residual --robot g1_dex3` leaves unset).
#   device: DEMO=box_lift bash tools/device/g1_residual_installment.sh   (carry [".whl", ".g1site"]; MIN minutes)
#   here:   for t in <files_at>/${DEMO}_part*.tar; do tar xf $t -C runs/residual_g1/$DEMO; done
#           wbm train residual --out runs/residual_g1/$DEMO --plot-only; wbm eval residual runs/residual_g1/$DEMO/cws_s0
# The plan is the committed data/plans/$DEMO.plan.npz (`wbm plan data/demos/$DEMO.npz`: the hybrid planner
# needs placo, which the GPU image lacks). Resumable on the same warm machine (runs/ stays between calls);
# across sessions a run starts over (a FlashSAC state at the recipe's widths is over what a call carries).
set -u
. tools/device/setup.sh
DEMO=${DEMO:-box_lift}; MIN=${MIN:-7.4}; ENVS=${ENVS:-2048}; VARIANTS=${VARIANTS:-cws,none}
# 3M transitions per variant with fp16 observations (534 + 555 floats): 12.8 GiB each (`buffer_bytes`); the
# recipe's 10M is 42.7 GiB, one variant only on an 80 GB card, and a 7-minute call fills far less of it.
EXTRA=(--flashsac.buffer-capacity 3000000 --flashsac.replay-obs-dtype float16 --eval-episodes 32)
if [ -n "${DRY_RUN:-}" ]; then
  MIN=20; ENVS=2
  EXTRA=(--iterations 2 --flashsac.num-steps 4 --flashsac.buffer-capacity 2000 --flashsac.learning-starts 16
         --flashsac.batch-size 32 --flashsac.actor-width 16 --flashsac.critic-width 16 --eval-episodes 2 --eval-steps 4)
fi
python3 -m wbm train residual --robot g1_dex3 --demo data/demos/$DEMO.npz --plan data/plans/$DEMO.plan.npz \
    --out runs/residual_g1/$DEMO --variants $VARIANTS --env.num-envs $ENVS --max-minutes $MIN --reserve-seconds 70 \
    "${EXTRA[@]}" --bundle-dir "$OUT" --jax-cache "${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}" \
    > "$OUT/residual_g1_$DEMO.log" 2>&1
rc=$?
tail -25 "$OUT/residual_g1_$DEMO.log"
echo "residual rc=$rc"
ls -la "$OUT"
exit $rc
