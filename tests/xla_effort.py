"""XLA's least optimization for the tests whose small programs compile far longer than they run.

`jax_disable_most_optimizations` (LLVM -O0, LLVM's expensive passes off) is a test-side switch: the library's
defaults are untouched, and the persistent compilation cache keys these programs apart from the optimized
ones (the key holds XLA's debug options). Measured (docs/benchmarks.md, "Test suite", third pass): the small
learners of tests/rl/test_rl_flashsac.py and tests/residual/test_variant_vmap.py 649 -> 392 CPU s, of
tests/rl/test_rl_checkpoint.py and tests/tracker/test_rl_extensions.py 157 -> 83. The G1 FlashSAC
residual job (tests/residual/conftest.py's `g1_job`, fifth pass): its iteration alone 203 -> 128 CPU s at -O0, the
G1 chain + G1 FlashSAC files 549 -> 465 CPU s (the third pass's "nothing" there, 780 -> 772, was measured while the
resume still compiled everything again); the Sharpa FlashSAC fixture (tests/residual/test_residual_flashsac.py)
421 -> 270, and the Sharpa PPO fixture (tests/residual/test_residual_training.py) 453 -> 349 (whole file, cold).
Runtime-bound tests (the FlashSAC-vs-PPO toy) must not use it.

`FAST_COMPILE` goes further for the programs whose compile is mostly code generation: XLA's older elemental
emitters instead of the MLIR fusion emitters, given as `jax.jit` compiler options (a debug option that neither
jax.config nor a context can set). Measured per program (docs/benchmarks.md, "Issue 31, seventh pass").
"""

from __future__ import annotations

import contextlib

import jax

# LLVM -O0 and the elemental emitters, as `jax.jit(..., compiler_options=...)`. Measured: one lowering of the G1
# batch-2 step (CPU s) default 100, fusion emitters off 74, -O0 56-72, both 42 (tests/residual/test_g1_task.py);
# the Sharpa PPO fixture's training (2 + 1 iterations, empty cache) 339 CPU s at -O0 alone (backend compiles
# 256 s), 231 with both on its init and iteration (113 s), 408 at LLVM -O1, 266 at -O1 without the fusion
# emitters (seventh pass). The G1 FlashSAC residual job (tests/residual/residual_jobs.py): the fifth pass measured
# its iteration alone 203 -> 238 CPU s with the emitters off; the whole job in a fresh process from an empty cache
# reads 369 / 398 -> 314 (eighth pass; -O0 on in both), and the two test files that share it 386 -> 320.
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}
# The same as XLA_FLAGS, for the `wbm train tracker` subprocesses (their whole process).
FAST_COMPILE_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"


def fast_compile_xla_flags(flags: str | None) -> str:
    """An XLA_FLAGS value (`flags`, None for unset) with `FAST_COMPILE_XLA_FLAGS` appended, for a subprocess."""
    return f"{flags or ''} {FAST_COMPILE_XLA_FLAGS}".strip()


@contextlib.contextmanager
def least_xla_optimization():
    """Every XLA compile inside (in any thread: a global flag, read at compile time) at the least optimization.

    A program compiled inside stays in jit's in-memory cache as compiled: a later call of the same jitted
    function with the same shapes in this process runs it unoptimized (same results up to rounding, slower).
    """
    before = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    try:
        yield
    finally:
        jax.config.update("jax_disable_most_optimizations", before)
