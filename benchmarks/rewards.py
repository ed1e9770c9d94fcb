"""Time the contact reward of one control step: wrenches from contacts, the
support function and `contact_terms`, for N envs x H hands x K parts.

    python benchmarks/rewards.py                       # 4096 and 16384 envs, default impl
    python benchmarks/rewards.py --num-envs 1024 --impl unrolled reduce matmul --max-chunk 16 24 48
    python benchmarks/rewards.py --include-human       # also build the human supports each call

Per call, the robot side is built from contacts (`primitive_wrenches` on
(N, H, K, C) contacts with E edges each -> (N, H, K, C*E, 6)), its support is
taken along a per-part basis (K, B, 6) -> (N, H, K, B), and `contact_terms`
reduces it against the human supports (precomputed per reference frame in
training, so outside the timing unless --include-human).

Memory: "XLA temp" is the compiled program's temporary buffer size from
`memory_analysis()` (exact, per program); "device peak" is the process-wide
peak reported by the device allocator (GPU only; cumulative over configs in
one run, so read it for the first/largest row); "RSS peak" is the process
high-water mark on the host (CPU runs).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.report import append_table
from wbm.rewards import contact as Cn
from wbm.rewards import wrench as W


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--num-envs", type=int, nargs="+", default=[4096, 16384], help="env counts N to time")
    ap.add_argument("--hands", type=int, default=2)
    ap.add_argument("--parts", type=int, default=2)
    ap.add_argument("--directions", type=int, default=512, help="basis size B")
    ap.add_argument("--contacts", type=int, nargs="+", default=[16], help="contacts C per hand and part")
    ap.add_argument("--edges", type=int, default=8, help="cone edges (the normal is added: 9 columns per contact)")
    ap.add_argument("--mu", type=float, default=0.1)
    ap.add_argument("--impl", nargs="+", default=["unrolled"], choices=["unrolled", "reduce", "matmul"])
    ap.add_argument("--max-chunk", type=int, nargs="+", default=[24], help="columns per fused chunk (impl=unrolled)")
    ap.add_argument("--include-human", action="store_true", help="also build the human supports inside the timed call")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--memory-only", action="store_true", help="compile and report XLA memory, do not time")
    ap.add_argument("--record", action="store_true", help="append the table, with the hardware, to docs/benchmarks.md (default: print only)")
    ap.add_argument("--notes", default="", help="extra text for the docs entry")
    return ap.parse_args(argv)


def make_inputs(rng, n, h, k, c, rc):
    """Random contacts on spheres of radius rc per part, ~70 % valid. -> points, normals, mask."""
    p = rng.normal(size=(n, h, k, c, 3)).astype(np.float32)
    p *= rc[None, None, :, None, None] / np.linalg.norm(p, axis=-1, keepdims=True)
    nrm = -p + 0.3 * rc[None, None, :, None, None] * rng.normal(size=p.shape).astype(np.float32)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    mask = rng.random((n, h, k, c)) < 0.7
    return p, nrm, mask


def build_step(args, impl, max_chunk, cfg):
    def sigma(basis, rc, pts, nrm, mask):
        w, wm = W.primitive_wrenches(pts, nrm, mask, args.mu, args.edges, rc)  # (N, H, K, C*E, 6)
        return W.support(basis, w, wm, impl=impl, max_chunk=max_chunk)  # (N, H, K, B)

    if args.include_human:

        def step(basis, rc, r_pts, r_nrm, r_mask, h_pts, h_nrm, h_mask):
            return Cn.contact_terms(sigma(basis, rc, h_pts, h_nrm, h_mask), sigma(basis, rc, r_pts, r_nrm, r_mask), cfg)

    else:

        def step(basis, rc, r_pts, r_nrm, r_mask, sigma_h):
            return Cn.contact_terms(sigma_h, sigma(basis, rc, r_pts, r_nrm, r_mask), cfg)

    return jax.jit(step), sigma


def device_peak_mb() -> float | None:
    stats = jax.devices()[0].memory_stats()
    if not stats or "peak_bytes_in_use" not in stats:
        return None
    return stats["peak_bytes_in_use"] / 2**20


def rss_peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def main(argv=None) -> None:
    args = parse_args(argv)
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}); jax {jax.__version__}")
    cfg = Cn.chord_contact_config()
    rng = np.random.default_rng(args.seed)
    h, k, b = args.hands, args.parts, args.directions
    rc = np.linspace(0.05, 0.12, k).astype(np.float32)  # per-part bounding radii
    basis = W.sample_basis(jax.random.PRNGKey(args.seed), b, jnp.asarray(rc))  # (K, B, 6)

    rows = []
    for n, c in [(n, c) for n in args.num_envs for c in args.contacts]:
        m_cols = c * (args.edges + 1)
        r_in = [jax.device_put(x) for x in make_inputs(rng, n, h, k, c, rc)]
        h_in = [jax.device_put(x) for x in make_inputs(rng, n, h, k, c, rc)]
        sigma_h = None
        for impl in args.impl:
            for max_chunk in args.max_chunk if impl == "unrolled" else [None]:
                step, sigma = build_step(args, impl, max_chunk or 24, cfg)
                if args.include_human:
                    call_args = (basis, jnp.asarray(rc), *r_in, *h_in)
                else:
                    if sigma_h is None:  # the human side once per size, with the default impl
                        sigma_h = jax.block_until_ready(jax.jit(build_step(args, "unrolled", 24, cfg)[1])(basis, jnp.asarray(rc), *h_in))
                    call_args = (basis, jnp.asarray(rc), *r_in, sigma_h)
                t0 = time.perf_counter()
                compiled = step.lower(*call_args).compile()
                compile_s = time.perf_counter() - t0
                mem = compiled.memory_analysis()
                temp_mb = mem.temp_size_in_bytes / 2**20 if mem is not None else float("nan")
                label = impl if impl != "unrolled" else f"unrolled/{max_chunk}"
                if args.memory_only:
                    rows.append([n, m_cols, label, "-", "-", "-", round(compile_s, 2), round(temp_mb, 1), "-", round(rss_peak_mb()), "-"])
                    print(f"N={n} M={m_cols} {label}: compile {compile_s:.1f} s, XLA temp {temp_mb:.1f} MiB")
                    continue
                for _ in range(args.warmup):
                    jax.block_until_ready(compiled(*call_args))
                times = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    out = compiled(*call_args)
                    jax.block_until_ready(out)
                    times.append(time.perf_counter() - t0)
                ms = 1e3 * statistics.median(times)
                ok = all(bool(jnp.all(jnp.isfinite(v))) for v in out.values())
                peak = device_peak_mb()
                rows.append(
                    [
                        n,
                        m_cols,
                        label,
                        round(ms, 3),
                        round(1e3 * min(times), 3),
                        round(n / (ms * 1e-3)),
                        round(compile_s, 2),
                        round(temp_mb, 1),
                        round(peak, 1) if peak is not None else "-",
                        round(rss_peak_mb()),
                        "yes" if ok else "NO",
                    ]
                )
                print(f"N={n} M={m_cols} {label}: {ms:.3f} ms (min {1e3 * min(times):.3f}), compile {compile_s:.1f} s, XLA temp {temp_mb:.1f} MiB")
                del out, compiled, step
    contacts = "/".join(str(c) for c in args.contacts)
    title = f"contact_terms: {h} hands x {k} parts x {b} directions x {contacts} contacts x {args.edges + 1} columns each"
    if args.memory_only:
        title += " (memory only)"
    if args.include_human:
        title += ", human side included"
    timing = f"Median and min of {args.repeats} calls after {args.warmup} warm-up calls, `jax.block_until_ready` on the outputs. "
    notes = (
        ("Compile only (no timing). " if args.memory_only else "")
        + "One jitted call = `primitive_wrenches` + `support` (per-part basis) + `contact_terms` for the robot side; "
        + ("the human side is built in the same call. " if args.include_human else "the human supports are precomputed. ")
        + ("" if args.memory_only else timing)
        + "XLA temp = `compiled.memory_analysis().temp_size_in_bytes`; device peak = allocator peak (GPU, process-wide); "
        "RSS peak = host process high-water mark. Impl `unrolled/<chunk>` is the default fused max-chain with "
        "<chunk> columns per fused kernel; `reduce` and `matmul` materialize (N, H, K, B, M) on the CPU."
    )
    if args.notes:
        notes += "\n\n" + args.notes
    append_table(
        title,
        ["envs", "M", "impl", "ms/call (median)", "ms (min)", "env-steps/s", "compile s", "XLA temp MiB", "device peak MiB", "RSS peak MiB", "finite"],
        rows,
        notes=notes,
        record=args.record,
    )


if __name__ == "__main__":
    main()
