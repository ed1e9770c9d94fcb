# One call, four jobs sharing the GPU: tracker PPO, residual box_lift and lid_open_close (cws/position/none
# side by side), inpainting training + planning benchmark (torch). All resumable: rerun to continue; bench_all.sh benchmarks the GPU alone.
. tools/device/setup.sh
MIN=${MIN:-6.8}
# Alone on the GPU first: the reward kernels and one G1 physics row (the 8192-env target of the sim issue).
timeout 70 python3 benchmarks/rewards.py --num-envs 4096 16384 --impl unrolled 2>&1 | tail -6
timeout -s TERM 60 python3 benchmarks/sim.py --scenes g1 --impl jax --modes physics --num-envs 8192 \
    --out "$OUT/sim_g1_8192.json" 2>&1 | tail -4
cp docs/benchmarks.md "$OUT/benchmarks_gpu.md"
(
  python3 -m wbm train inpaint --preset gpu --device cuda --out runs/inpaint_gpu --max-minutes ${INPAINT_MIN:-4.5} --threads 4 \
      --ship "$OUT/inpaint_ckpt" > "$OUT/inpaint.log" 2>&1
  python3 benchmarks/planning.py --planners inpaint --device cuda --batch-sizes 1 64 1024 --clips 8 \
      --notes "measured while three MJX training jobs shared the GPU (lower bounds)" > "$OUT/planning_bench.log" 2>&1
  cp docs/benchmarks.md "$OUT/benchmarks_planning.md"
  cp runs/inpaint_gpu/*.csv runs/inpaint_gpu/*.png "$OUT/" 2>/dev/null
) &
for demo in box_lift lid_open_close; do
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.18 python3 -m wbm train residual --demo data/demos/$demo.npz --out runs/residual/$demo \
      --variants cws,position,none --flashsac.num-envs ${RESIDUAL_ENVS:-1024} --max-minutes $MIN \
      --reserve-seconds 70 --eval-episodes 32 --bundle-dir "$OUT/residual" > "$OUT/residual_$demo.log" 2>&1 &
done
XLA_PYTHON_CLIENT_MEM_FRACTION=0.35 python3 -m wbm train tracker --motions data/motions --out runs/tracker \
    --ppo.num-envs 4096 --train.iterations 5000 --train.keep-checkpoints 1 --train.no-save-env-state \
    --max-minutes $MIN --no-progress-bar > "$OUT/tracker_train.log" 2>&1
echo "tracker rc=$?"
wait
grep -E "iter |tracker:" "$OUT/tracker_train.log" | tail -12
tail -4 "$OUT/inpaint.log"; tail -12 "$OUT/planning_bench.log"
for demo in box_lift lid_open_close; do tail -12 "$OUT/residual_$demo.log"; done
tar cf "$OUT/tracker_run.tar" runs/tracker
nvidia-smi --query-gpu=memory.used --format=csv
ls -la "$OUT" "$OUT/residual"
