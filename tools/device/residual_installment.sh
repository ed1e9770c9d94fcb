# One GPU installment of the contact-reward ablation on one Sharpa demo (the paper's comparison: cws vs
# position vs none, side by side in one compiled program, FlashSAC with the release's Sharpa recipe).
#   device: DEMO=box_lift bash tools/device/residual_installment.sh   (carry [".whl"]; MIN minutes)
#   here:   for t in <files_at>/${DEMO}_part*.tar; do tar xf $t -C runs/residual/$DEMO; done
#           wbm train residual --out runs/residual/$DEMO --plot-only; wbm eval residual runs/residual/$DEMO/cws_s0
# Resumable on the same warm machine (runs/ stays between calls); across sessions it starts over: a
# FlashSAC training state at the recipe's widths (two 512-wide critics, their targets, Adam moments) is
# ~150 MB per variant, over what a call can carry. What comes back: the bundle (results, CSVs, curves and
# each run's policy, < 15 MiB a part) refreshed at the end; the log.
set -u
. tools/device/setup.sh
DEMO=${DEMO:-box_lift}; MIN=${MIN:-7.4}; ENVS=${ENVS:-2048}; VARIANTS=${VARIANTS:-cws,position,none}
# 2,048 envs and a 1.5M-transition buffer per variant (13.3 GiB each: fp32 observations and next
# observations, 551 + 602 floats): three at the recipe's 4.19M would need 111 GiB, over an 80 GB card.
EXTRA=(--flashsac.buffer-capacity 1500000 --eval-episodes 32)
if [ -n "${DRY_RUN:-}" ]; then
  MIN=20; ENVS=2
  EXTRA=(--iterations 2 --flashsac.buffer-capacity 2000 --flashsac.learning-starts 16 --flashsac.batch-size 32
         --eval-episodes 2 --eval-steps 4)
fi
python3 -m wbm train residual --demo data/demos/$DEMO.npz --out runs/residual/$DEMO --variants $VARIANTS \
    --env.num-envs $ENVS --max-minutes $MIN --reserve-seconds 70 "${EXTRA[@]}" --bundle-dir "$OUT" \
    --jax-cache "${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}" > "$OUT/residual_$DEMO.log" 2>&1
rc=$?
tail -25 "$OUT/residual_$DEMO.log"
echo "residual rc=$rc"
ls -la "$OUT"
exit $rc
