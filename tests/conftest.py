"""Suite-wide settings: CPU-only JAX, a run-local persistent compilation cache, and the parallel schedule.

Compilation cache. MJX compiles of the G1 cost a minute of one core each; the
persistent cache (`.cache/jax` in the checkout unless JAX_COMPILATION_CACHE_DIR
is set) shares a program between tests, workers and reruns. It is given as
environment variables so that the subprocesses the suite starts (the `wbm
train tracker` runs, the preflight dry run, the sharding test) read and fill it
too. JAX only caches compiles longer than a minimum time (1 s by default); 0.2 s
keeps the many small learner and kinematics programs, so that a rerun compiles
almost nothing.

Parallel schedule. `-n auto` (pyproject's addopts) runs one pytest-xdist worker
per core, at most 4, with `--dist loadgroup`: every test file is one group (its
module fixtures are built once), and files that read one of `SHARED_FIXTURES`
(a session fixture that costs a compile or a training run) are one group, so the
fixture is built once per run. The longest groups (`LONGEST_FIRST`) start first:
a multi-minute test started last would leave the other core idle
(`--no-loadscope-reorder` keeps this order; xdist would otherwise start the
groups with the most tests first, whatever they cost). `-n 0` runs the suite in
one process (for `--pdb`).
"""

from __future__ import annotations

import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(REPO / ".cache" / "jax"))
# Every program, however small, goes into the cache: the suite's eager ops and small jits (~25 ms each, ~100 s of a
# warm rerun at the old 0.2 s floor) are read back in ~5 ms. A warm rerun 904 -> 750 CPU s; from an empty cache too a
# process meets the same small program again (three files 65.9 -> 53.4 s). 2-core AMD EPYC, 2026-12-25;
# docs/benchmarks.md, "Issue 31, eleventh pass". Subprocesses inherit it.
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")  # -1: no size floor, no override
# The JAX commands' setting (`wbm.tracker.train.hoist_closed_over_constants`) for the in-process tests and every
# subprocess: closed-over arrays become program arguments. The suite from an empty cache 1,910 -> 1,725 CPU s
# (16.3 -> 14.6 min), its compilation cache 1.2 GB -> 46 MB (2-core AMD EPYC, quiet, 2026-12-25).
os.environ.setdefault("JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS", "True")

MAX_WORKERS = 4  # each worker holds its compiled MJX programs (1-3 GiB); more cores rarely have tests left to share

# (folder of the conftest that defines it, fixture name): session fixtures that cost a compile or a training run.
SHARED_FIXTURES = {
    ("tests/tracker", "trained"),  # a `wbm train tracker` subprocess: the G1 tracker's MJX step and PPO
    ("tests/sim", "toy_run"),  # the toy MJX task's scan, compiled once
    ("tests/inpaint", "tiny_run"),  # a tiny inpainting model trained for ~15 s
    ("tests/residual", "g1_job"),  # a G1 FlashSAC residual job: the G1 chain reads it, the G1 FlashSAC test resumes it
}

# The files (with their groups) started first, longest first: a multi-minute test started last leaves the other
# worker idle. Seconds per file (wall, one worker of two, the shared 2-core CPU) in the two full runs of 2026-12-23/24
# (docs/benchmarks.md, "Test suite"): from an empty compile cache (load 5-10) / with a warm cache (load 2-4).
LONGEST_FIRST = (
    "tests/rl/test_rl_flashsac.py",  # 2368 / ~720: the FlashSAC-vs-PPO toy (runtime-bound) and eight small learners
    "tests/tracker/test_tracker_training.py",  # the `trained` group with test_tracker_eval.py: 1267 / ~540
    "tests/residual/test_residual_training.py",  # 797 / ~600: the PPO fixture
    "tests/tools/test_device_preflight.py",  # 1423 / 280: the tracker installment dry run
    # The `g1_job` group: the G1 chain (668 / 370) and the G1 FlashSAC test (1208 / 975) share one G1 job, trained
    # at -O0, since 2026-12-24 (fifth pass: the two files alone with -n 0 from an empty cache 977 -> 465 CPU s;
    # eighth pass, its init and iteration also without XLA's fusion emitters: 386 -> 320)
    "tests/residual/test_g1_chain.py",
    "tests/residual/test_g1_flashsac.py",
    "tests/residual/test_g1_task.py",  # 1150 / ~230: G1 MJX vs MuJoCo C at batch 2
    "tests/residual/test_residual_flashsac.py",  # 447 / 362: the FlashSAC fixture
)


def pytest_configure(config):
    import jax

    cache = pathlib.Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    cache.mkdir(parents=True, exist_ok=True)
    # Also as config: a plugin that imported jax before this file would have missed the variables.
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", int(os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"]))
    jax.config.update("jax_use_simplified_jaxpr_constants", os.environ["JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS"].lower() in ("1", "true"))


@pytest.fixture
def least_optimized_xla():
    """The test's XLA compiles at the least optimization (`tests/xla_effort.py`): for tests that compile for far
    longer than they run; never for a runtime-bound one (the FlashSAC-vs-PPO toy)."""
    from xla_effort import least_xla_optimization

    with least_xla_optimization():
        yield


def pytest_xdist_auto_num_workers(config) -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, MAX_WORKERS))


def _shared_fixtures_of(item) -> set[tuple[str, str]]:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return set()
    out = set()
    for name in info.names_closure:
        for fixturedef in info.name2fixturedefs.get(name, ()):
            key = (fixturedef.baseid, name)
            if key in SHARED_FIXTURES:
                out.add(key)
    return out


def _file_groups(items) -> dict[str, str]:
    """Test file -> group name: files joined (union-find) when they read the same shared fixture."""
    parent: dict[str, str] = {}

    def find(x: str) -> str:
        parent.setdefault(x, x)
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for item in items:
        path = item.nodeid.split("::", 1)[0]
        find(path)
        for baseid, name in _shared_fixtures_of(item):
            parent[find(path)] = find(f"fixture:{baseid}/{name}")
    return {path: find(path) for path in {item.nodeid.split("::", 1)[0] for item in items}}


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """Groups for `--dist loadgroup`; the groups of `LONGEST_FIRST` first, in its order, then the rest as collected."""
    groups = _file_groups(items)
    rank: dict[str, int] = {}
    for path in LONGEST_FIRST:
        if path in groups:
            rank.setdefault(groups[path], len(rank))
    for item in items:
        group = groups[item.nodeid.split("::", 1)[0]]
        item.add_marker(pytest.mark.xdist_group(group))
        rank.setdefault(group, len(rank))
    order = {id(item): (rank[groups[item.nodeid.split("::", 1)[0]]], i) for i, item in enumerate(items)}
    items.sort(key=lambda item: order[id(item)])
