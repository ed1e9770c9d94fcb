# One GPU call that trains the shipped inpainting planner (the "gpu" preset) on the committed motion library:
#   device: bash tools/device/inpaint_installment.sh     (carry [".whl", ".g1site"]; MIN minutes of training)
#   here:   copy <files_at>/inpaint_ckpt/* to data/checkpoints/inpaint/, rerun `wbm eval plan`, commit
# Self-contained: torch (the GPU image's), the torch FK from the G1 URDF in .g1site, no placo, no rich.
# `--max-minutes` ends both stages inside the call's limit. The training state (float32 weights + Adam moments,
# ~43 MB at the gpu preset) is over the 16 MiB a returned file may hold, so only the shipped float16 model
# (7.3 MB) and the loss log come back: a call killed before the end returns nothing but its log.
# DRY_RUN=1 (the CPU preflight) shrinks it.
set -u
. tools/device/setup.sh
MIN=${MIN:-6.0}; DEVICE=cuda; STEPS=""
if [ -n "${DRY_RUN:-}" ]; then MIN=0.6; DEVICE=cpu; STEPS="--tokenizer-steps 6 --pose-steps 6 --batch-size 4"; fi
rm -rf runs/inpaint_gpu && mkdir -p runs
python3 -m wbm train inpaint --motions data/motions --preset gpu --device $DEVICE $STEPS --out runs/inpaint_gpu \
    --max-minutes $MIN --threads 4 --ship "$OUT/inpaint_ckpt" > "$OUT/inpaint_train.log" 2>&1
rc=$?
cp runs/inpaint_gpu/log.csv "$OUT/inpaint_log.csv" 2>/dev/null
tail -6 "$OUT/inpaint_train.log"
echo "inpaint rc=$rc"
ls -la "$OUT" "$OUT/inpaint_ckpt" 2>/dev/null
exit $rc
