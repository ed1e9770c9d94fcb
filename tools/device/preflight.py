"""Preflight of a GPU device command on this CPU machine: the exact script, tiny sizes, the GPU image's imports.

    python tools/device/preflight.py tools/device/tracker_installment.sh --expect tracker_run.tar.gz

A GPU start is scarce (minutes of a 30-minute lease, often refused), so a command that dies at an import or
a typo wastes it. The preflight runs the same shell script here with

* `WBM_PREFLIGHT=1` and `DRY_RUN=1` (the scripts shrink env counts, iterations and minutes),
  `JAX_PLATFORMS=cpu`, `OUT` a scratch folder;
* the carried wheels checked: `.whl/*.whl` installed together into a scratch target for CPython 3.12 /
  manylinux x86_64 (the GPU image's interpreter), which catches a missing or doubled wheel; without `.whl`
  (CI), the package list of `../shared/tools/device-wheels.sh` is read and mapped to modules through the
  local installs;
* an import guard: Python runs with `-S` (no site-packages) and sees, besides the standard library and the
  repository, only a scratch folder of links to the local installs of the GPU image's modules
  (`DEVICE_IMAGE_MODULES`) and the wheels' modules: placo, pinocchio, viser, example-robot-data,
  onnxruntime, rich, matplotlib ... are absent here as they are there (an import fails, and
  `importlib.util.find_spec` answers None, so optional imports take their fallback paths);
* the script run in a scratch copy of what travels (`stage_tree`), so that leftovers of this checkout
  (an earlier run's `runs/`) do not change what it does;
* the G1 URDF from `.g1site/` (built here from the installed example-robot-data when missing), as it travels;
* the size of what travels (tracked and untracked-not-ignored files plus the carried `.whl` and `.g1site`)
  against the device tool's 64 MiB, after the wheels' test data is dropped (`slim_wheels`: mujoco-mjx's
  `test_data/` meshes are 7 of the wheels' 19.5 MB, and the tree with the tracker state is 50 MB).

Exit status 0 when the script exits 0, every `--expect`ed file is under OUT and the tree fits.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import pathlib
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile

REPO = pathlib.Path(__file__).resolve().parents[2]
WHEEL_DIR = REPO / ".whl"
G1SITE = REPO / ".g1site"
WHEEL_SCRIPT = REPO.parent / "shared" / "tools" / "device-wheels.sh"

# Top-level modules of the GPU image (tools/device/README.md; the workplace's KINDS.md: PyTorch, Triton, JAX with
# CUDA, CuPy, Python 3.12) and of their own dependencies. Nothing else is there.
DEVICE_IMAGE_MODULES = frozenset(
    {
        "jax", "jaxlib", "jax_plugins", "jax_cuda12_plugin", "jax_cuda12_pjrt", "jax_cuda13_plugin",
        "jax_cuda13_pjrt", "ml_dtypes", "opt_einsum", "numpy", "scipy",
        "torch", "torchgen", "functorch", "triton", "cupy", "cupyx", "cupy_backends", "fastrlock", "nvidia",
        "typing_extensions", "sympy", "mpmath", "networkx", "jinja2", "markupsafe", "fsspec", "filelock",
        "packaging", "setuptools", "pkg_resources", "_distutils_hack", "pip",
    }
)
TRAVEL_LIMIT_BYTES = 64 * 2**20  # the device tool's limit on the working tree and carried paths of a call
# The tool counts each file in whole 4 KiB blocks: on 2026-12-24 it refused a call whose byte sum was 63.8 MiB
# (951 tracked files, .whl, .g1site) and whose 4-KiB-rounded sum was 65.8 MiB.
TRAVEL_BLOCK_BYTES = 4096
CARRIED = (".whl", ".g1site")  # what the device commands carry (tools/device/README.md)
WHEEL_DROP_DIRS = ("test_data",)  # wheel members below a folder of this name: data of a package's own tests

# Wheel platform tags of the GPU image (as ../shared/tools/device-wheels.sh downloads them).
PLATFORMS = ("manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64")


def _top_level_of_tree(root: pathlib.Path) -> set[str]:
    """Importable top-level names in an installed site folder."""
    names = set()
    for p in root.iterdir():
        if p.name.endswith((".dist-info", ".data")) or p.name in ("__pycache__", "bin"):
            continue
        if p.is_dir():
            names.add(p.name)
        elif p.suffix in (".py", ".so", ".pyd"):
            names.add(p.name.split(".")[0])
    return names


def wheel_modules_from_wheels(wheel_dir: pathlib.Path, scratch: pathlib.Path) -> set[str]:
    """Install every carried wheel together for CPython 3.12 into `scratch`; its top-level modules."""
    wheels = sorted(wheel_dir.glob("*.whl"))
    if not wheels:
        raise SystemExit(f"preflight: {wheel_dir} holds no wheels; run ../shared/tools/device-wheels.sh")
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-compile", "--target",
           str(scratch), "--python-version", "3.12", "--implementation", "cp", "--only-binary=:all:"]
    for plat in PLATFORMS:
        cmd += ["--platform", plat]
    done = subprocess.run(cmd + [str(w) for w in wheels], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"preflight: the wheels in {wheel_dir} do not install together:\n{done.stderr.strip()}")
    return _top_level_of_tree(scratch)


def slim_wheel(wheel: pathlib.Path) -> int:
    """Rewrites `wheel` without its members below a `WHEEL_DROP_DIRS` folder (and their RECORD lines), atomically;
    the bytes saved (0: nothing to drop, file untouched)."""
    with zipfile.ZipFile(wheel) as src:
        members = src.infolist()
        drop = {m.filename for m in members if set(m.filename.split("/")[:-1]) & set(WHEEL_DROP_DIRS)}
        if not drop:
            return 0
        tmp = wheel.with_name(wheel.name + ".tmp")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for m in members:
                if m.filename in drop:
                    continue
                data = src.read(m)
                if m.filename.endswith(".dist-info/RECORD"):
                    lines = data.decode().splitlines(keepends=True)
                    data = "".join(line for line in lines if line.split(",", 1)[0] not in drop).encode()
                dst.writestr(m, data)
    before = wheel.stat().st_size
    os.replace(tmp, wheel)
    return before - wheel.stat().st_size


def travelling_files(repo: pathlib.Path = REPO, carried: tuple[str, ...] = CARRIED) -> set[pathlib.Path]:
    """What a device call sends: git's tracked and untracked-not-ignored files plus the carried paths."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=repo,
                            capture_output=True, check=True).stdout.decode().split("\0")
    files = {repo / f for f in listed if f}
    for c in carried:
        root = repo / c
        files |= {root} if root.is_file() else {p for p in root.rglob("*") if p.is_file() or p.is_symlink()}
    return {f for f in files if f.is_file() or f.is_symlink()}


def travel_bytes(repo: pathlib.Path = REPO, carried: tuple[str, ...] = CARRIED) -> int:
    """Bytes a device call counts against its limit (`travelling_files`, each rounded up to whole
    `TRAVEL_BLOCK_BYTES` blocks; links count as nothing)."""
    blocks = lambda size: -(-size // TRAVEL_BLOCK_BYTES) * TRAVEL_BLOCK_BYTES
    return sum(blocks(f.stat().st_size) for f in travelling_files(repo, carried) if not f.is_symlink())


def stage_tree(dest: pathlib.Path, repo: pathlib.Path = REPO) -> pathlib.Path:
    """A copy of what travels in `dest`, links kept as links: the script runs there, as on the machine, so that
    ignored leftovers of this checkout (an earlier run's `runs/`, build folders) cannot change what it does."""
    for f in travelling_files(repo):
        target = dest / f.relative_to(repo)
        target.parent.mkdir(parents=True, exist_ok=True)
        if f.is_symlink():
            target.symlink_to(os.readlink(f))
        else:
            shutil.copy2(f, target)
    return dest


def wheel_package_names(script: pathlib.Path = WHEEL_SCRIPT) -> list[str]:
    """The packages that the wheel script downloads into `.whl` (its `pip download ... -d .whl NAMES` command)."""
    if not script.is_file():
        raise SystemExit(f"preflight: neither {WHEEL_DIR} nor {script} exists; cannot tell what the GPU run carries")
    text = script.read_text().replace("\\\n", " ")
    for line in text.splitlines():
        if "pip download" in line and re.search(r"-d \.whl(\s|$)", line):
            tokens = line.split("-d .whl", 1)[1].split()
            return [t.split("==")[0] for t in tokens if re.fullmatch(r"[A-Za-z0-9_.\-]+(==[A-Za-z0-9.]+)?", t)]
    raise SystemExit(f"preflight: {script} has no `pip download ... -d .whl` command")


def wheel_modules_from_names(names: list[str]) -> set[str]:
    """Top-level modules of the named packages, read from their local installs (CI has no `.whl`)."""
    modules = set()
    for name in names:
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            print(f"preflight: {name} is not installed here; its modules are not allowed", file=sys.stderr)
            continue
        top = dist.read_text("top_level.txt")
        if top:
            modules |= {line.strip() for line in top.splitlines() if line.strip()}
            continue
        for f in dist.files or ():
            first = f.parts[0]
            if first.endswith((".dist-info", ".data")) or first in ("..", "__pycache__", "bin"):
                continue
            if len(f.parts) > 1 or f.suffix in (".py", ".so"):
                modules.add(first.split(".")[0])
    return modules


def device_site_view(allowed: set[str], dest: pathlib.Path) -> int:
    """Links in `dest` to this interpreter's installs of the `allowed` top-level modules, their metadata and
    bundled libraries (`<pkg>.libs`); returns how many modules were linked."""
    site = pathlib.Path(sysconfig.get_path("purelib"))
    dest.mkdir(parents=True)
    linked = 0
    for p in site.iterdir():
        name = p.name.split(".")[0] if p.is_file() else p.name
        if p.is_dir() and p.name.endswith(".libs") and p.name[: -len(".libs")] in allowed:
            (dest / p.name).symlink_to(p)
        elif (p.is_dir() and name in allowed) or (p.is_file() and p.suffix in (".py", ".so") and name in allowed):
            (dest / p.name).symlink_to(p)
            linked += 1
    for info in site.glob("*.dist-info"):
        top = (info / "top_level.txt").read_text().split() if (info / "top_level.txt").is_file() else []
        dist_name = info.name.split("-")[0].lower().replace("-", "_")
        if dist_name in allowed or (top and all(t in allowed for t in top)):
            (dest / info.name).symlink_to(info)
    return linked


def ensure_g1site(dest: pathlib.Path = G1SITE) -> pathlib.Path:
    """`.g1site/`: the G1 URDF folder and the example-robot-data metadata, no meshes (the MJX model uses none)."""
    rel = pathlib.Path("cmeel.prefix/share/example-robot-data/robots/g1_description")
    if (dest / rel / "urdf").is_dir():
        return dest
    dist = importlib.metadata.distribution("example-robot-data")
    src = pathlib.Path(str(dist.locate_file(rel)))
    tmp = pathlib.Path(tempfile.mkdtemp(dir=dest.parent, prefix=".g1site_tmp"))
    shutil.copytree(src / "urdf", tmp / rel / "urdf")
    (tmp / rel / "meshes").mkdir()
    info = pathlib.Path(str(dist.locate_file(f"example_robot_data-{dist.version}.dist-info")))
    shutil.copytree(info, tmp / info.name)
    tmp.rename(dest)
    return dest


def preflight(script: pathlib.Path, expect: list[str], wheel_names: list[str] | None = None, keep: bool = False,
              timeout_s: float = 1800.0, out: pathlib.Path | None = None) -> int:
    """Run `script` as the GPU machine would, on this CPU (module docstring); the exit status.

    `out`: the folder that stands for `$OUT` (created; default: one inside the scratch folder)."""
    scratch = pathlib.Path(tempfile.mkdtemp(prefix="wbm_preflight_"))
    out = scratch / "out" if out is None else pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if wheel_names is None and WHEEL_DIR.is_dir() and any(WHEEL_DIR.glob("*.whl")):
        saved = sum(slim_wheel(w) for w in sorted(WHEEL_DIR.glob("*.whl")))
        if saved:
            print(f"preflight: dropped the wheels' test data ({saved / 2**20:.1f} MiB)", flush=True)
        allowed = wheel_modules_from_wheels(WHEEL_DIR, scratch / "site")
        source = f"{len(list(WHEEL_DIR.glob('*.whl')))} wheels in {WHEEL_DIR} (installed together for cp312)"
    else:
        names = wheel_package_names() if wheel_names is None else wheel_names
        allowed = wheel_modules_from_names(names)
        source = f"the packages {names}"
    allowed |= DEVICE_IMAGE_MODULES
    linked = device_site_view(allowed, scratch / "device_site")
    ensure_g1site()
    # `python3` / `python` of the script: this interpreter without its site-packages (-S).
    bindir = scratch / "bin"
    bindir.mkdir()
    for name in ("python3", "python"):
        (bindir / name).write_text(f'#!/bin/sh\nexec "{sys.executable}" -S "$@"\n')
        (bindir / name).chmod(0o755)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST", "MUJOCO_GL", "PYTHON"))}
    env.update(
        WBM_PREFLIGHT="1", DRY_RUN="1", OUT=str(out), JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1",
        WBM_PREFLIGHT_SITE=str(scratch / "device_site"), PATH=f"{bindir}{os.pathsep}{env.get('PATH', '')}",
        JAX_COMPILATION_CACHE_DIR=str(REPO / ".cache" / "jax"),
    )
    print(f"preflight: {script} with {source}; {linked} modules visible besides the stdlib; OUT={out}", flush=True)
    tree = stage_tree(scratch / "tree")
    inside = script.is_relative_to(REPO)  # a repository script runs from the staged copy; a scratch one as given
    try:
        done = subprocess.run(["bash", str(tree / script.relative_to(REPO) if inside else script)], cwd=tree,
                              env=env, timeout=timeout_s)
        rc = done.returncode
    except subprocess.TimeoutExpired:
        print(f"preflight: {script} ran past {timeout_s:.0f} s", file=sys.stderr)
        rc = 124
    missing = [name for name in expect if not (out / name).is_file()]
    if missing:
        print(f"preflight: OUT lacks {missing}; it holds {sorted(p.name for p in out.iterdir())}", file=sys.stderr)
    travel = travel_bytes()
    fits = travel <= TRAVEL_LIMIT_BYTES
    print(f"preflight: the call would send {travel / 2**20:.1f} MiB (tree and {', '.join(CARRIED)}; limit "
          f"{TRAVEL_LIMIT_BYTES / 2**20:.0f} MiB){'' if fits else ': TOO LARGE, the device tool refuses it'}", flush=True)
    ok = rc == 0 and not missing and fits
    print(f"preflight: {'PASSED' if ok else 'FAILED'} (script exit {rc})")
    if keep:
        print(f"preflight: kept {scratch}")
    else:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0 if ok else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("script", type=pathlib.Path, help="the device command's script, e.g. tools/device/tracker_installment.sh")
    ap.add_argument("--expect", nargs="*", default=[], help="files the script must leave under $OUT")
    ap.add_argument("--wheels", nargs="*", default=None,
                    help="package names carried as wheels (default: .whl/, else ../shared/tools/device-wheels.sh)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder (OUT, the linked site view)")
    ap.add_argument("--timeout", type=float, default=1800.0)
    ap.add_argument("--out", type=pathlib.Path, default=None, help="the folder standing for $OUT (kept)")
    a = ap.parse_args(argv)
    return preflight(a.script.resolve(), a.expect, a.wheels, a.keep, a.timeout, a.out)


if __name__ == "__main__":
    sys.exit(main())
