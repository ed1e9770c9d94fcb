"""The GPU preflight: the device scripts run on the CPU as the GPU image would run them, and the tracker
installment hands back a tar that becomes the committed training state and a results row."""

from __future__ import annotations

import importlib.util
import os
import pathlib

import pytest
from xla_effort import fast_compile_xla_flags

REPO = pathlib.Path(__file__).resolve().parents[2]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "tools" / "device" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


preflight = _load("preflight")

WHEELS = ["mujoco", "mujoco-mjx", "trimesh", "etils", "absl-py", "safetensors", "optax", "chex", "toolz", "tyro",
          "docstring-parser", "typeguard"]


def _cli_script(tmp_path) -> pathlib.Path:
    script = tmp_path / "cli.sh"
    script.write_text(". tools/device/setup.sh\npython3 -m wbm train tracker --help > \"$OUT/help.txt\"\n")
    return script


def test_a_wheel_set_without_tyro_fails_the_preflight_as_it_failed_the_gpu_run(tmp_path):
    assert preflight.preflight(_cli_script(tmp_path), ["help.txt"], [w for w in WHEELS if w != "tyro"]) == 1


def test_the_full_wheel_set_runs_the_cli_and_hides_what_the_gpu_image_lacks(tmp_path):
    out = tmp_path / "out"
    assert preflight.preflight(_cli_script(tmp_path), ["help.txt"], WHEELS, out=out) == 0
    assert "--ppo.num-envs" in (out / "help.txt").read_text()
    probe = tmp_path / "probe.sh"
    probe.write_text(
        ". tools/device/setup.sh\npython3 -c 'import importlib.util as u; "
        "print(*[m for m in (\"placo\", \"pinocchio\", \"viser\", \"example_robot_data\", \"onnxruntime\", \"rich\", "
        "\"matplotlib\", \"tyro\", \"mujoco\", \"jax\") if u.find_spec(m)])' > \"$OUT/visible.txt\"\n"
    )
    assert preflight.preflight(probe, ["visible.txt"], WHEELS, out=out) == 0
    assert (out / "visible.txt").read_text().split() == ["tyro", "mujoco", "jax"]


def test_the_wheel_script_lists_what_the_cli_needs():
    if not preflight.WHEEL_SCRIPT.is_file():
        pytest.skip(f"{preflight.WHEEL_SCRIPT} is not beside this checkout")
    names = preflight.wheel_package_names()
    assert {"tyro", "mujoco-mjx", "optax", "safetensors", "docstring-parser", "typeguard"} <= set(names)


@pytest.mark.slow
def test_tracker_installment_dry_run_then_ingest(tmp_path, monkeypatch):
    """The exact GPU command at dry-run sizes (an MJX compile on the CPU), then its ingestion.

    The script's `wbm train tracker` compiles at LLVM -O0 without XLA's fusion emitters (XLA_FLAGS, as the tracker
    fixtures do, tests/xla_effort.py): its MJX programs in about half the CPU time, and 2 iterations of 2 envs do not
    need fast code; the command, its files and their ingestion are the same (this test from an empty cache with the
    emitters off: 223 CPU s, load 1.1, 2026-12-24)."""
    # preflight passes it on to the script
    monkeypatch.setenv("XLA_FLAGS", fast_compile_xla_flags(os.environ.get("XLA_FLAGS")))
    out = tmp_path / "out"
    script = REPO / "tools" / "device" / "tracker_installment.sh"
    assert preflight.preflight(script, ["tracker_run.tar.gz", "tracker_train.log"], WHEELS, out=out) == 0
    ingest = _load("ingest_tracker")
    results = tmp_path / "results.md"
    results.write_text("# Results\n")
    args = [str(out), "--gpu", "CPU preflight", "--run-dir", str(tmp_path / "run"), "--state-dir",
            str(tmp_path / "state"), "--ship", str(tmp_path / "ship"), "--results", str(results), "--no-eval"]
    assert ingest.main(args) == 0
    state = tmp_path / "state"
    assert sorted(p.name for p in state.iterdir()) == ["checkpoints", "progress.csv.gz", "run.json"]
    (ckpt,) = (state / "checkpoints").iterdir()
    assert sorted(p.name for p in ckpt.iterdir()) == ["config.json", "policy.safetensors", "train_state.safetensors"]
    assert (tmp_path / "ship" / "policy.safetensors").is_file()
    rows = [line for line in results.read_text().splitlines() if line.startswith("| 1 |")]
    assert len(rows) == 1 and "| CPU preflight |" in rows[0]


def test_ingest_takes_the_gzipped_tar_then_an_older_calls_plain_one_and_names_the_folder_without_either(tmp_path):
    """The script hands back `tracker_run.tar.gz` since an uncompressed tar outgrew the tool's 16 MiB per file."""
    from wbm.tracker.installments import InstallmentError

    ingest = _load("ingest_tracker")
    with pytest.raises(InstallmentError, match=f"{tmp_path}: no tracker_run.tar.gz or tracker_run.tar"):
        ingest.returned_run_tar(tmp_path)
    (tmp_path / "tracker_run.tar").write_bytes(b"")
    assert ingest.returned_run_tar(tmp_path).name == "tracker_run.tar"
    (tmp_path / "tracker_run.tar.gz").write_bytes(b"")
    assert ingest.returned_run_tar(tmp_path).name == "tracker_run.tar.gz"


def test_slim_wheel_drops_test_data_and_its_record_lines(tmp_path):
    import zipfile

    wheel = tmp_path / "pkg-1.0-py3-none-any.whl"
    record = "pkg/__init__.py,sha256=a,1\npkg/test_data/mesh.stl,sha256=b,9\npkg/data/table.csv,sha256=c,3\n"
    with zipfile.ZipFile(wheel, "w") as z:
        z.writestr("pkg/__init__.py", "x = 1\n")
        z.writestr("pkg/test_data/mesh.stl", "0" * 100_000)
        z.writestr("pkg/data/table.csv", "1,2\n")
        z.writestr("pkg-1.0.dist-info/RECORD", record)
    assert preflight.slim_wheel(wheel) > 0
    with zipfile.ZipFile(wheel) as z:
        assert sorted(z.namelist()) == ["pkg-1.0.dist-info/RECORD", "pkg/__init__.py", "pkg/data/table.csv"]
        assert z.read("pkg/__init__.py") == b"x = 1\n"
        assert z.read("pkg-1.0.dist-info/RECORD").decode() == "pkg/__init__.py,sha256=a,1\npkg/data/table.csv,sha256=c,3\n"
    assert preflight.slim_wheel(wheel) == 0  # nothing left to drop: untouched
    assert not list(tmp_path.glob("*.tmp"))


def test_travel_size_counts_tracked_untracked_and_carried_not_ignored(tmp_path):
    import subprocess

    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / ".gitignore").write_text("/runs/\n/.whl/\n")
    (tmp_path / "tracked.txt").write_bytes(b"a" * 10)
    subprocess.run(["git", "-C", str(tmp_path), "add", "tracked.txt", ".gitignore"], check=True)
    (tmp_path / "untracked.txt").write_bytes(b"b" * 20)
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "big.bin").write_bytes(b"c" * 1000)  # ignored, not carried: does not travel
    (tmp_path / ".whl").mkdir()
    (tmp_path / ".whl" / "w.whl").write_bytes(b"d" * 300)  # ignored but carried
    size = preflight.travel_bytes(tmp_path, carried=(".whl", ".g1site"))
    # four small files, each a whole 4 KiB block as the device tool counts them
    assert size == 4 * preflight.TRAVEL_BLOCK_BYTES
    (tmp_path / "tracked.txt").write_bytes(b"a" * (preflight.TRAVEL_BLOCK_BYTES + 1))
    assert preflight.travel_bytes(tmp_path, carried=(".whl", ".g1site")) == 5 * preflight.TRAVEL_BLOCK_BYTES


def test_the_readme_venv_and_built_carry_folders_are_ignored():
    """CI (and the README) create `.venv` in the checkout: unignored, it counted as travelling (2.4 GiB)."""
    import subprocess

    paths = [".venv/bin/python", ".whl/x.whl", ".g1site/x.py", ".warp1/part"]
    done = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=REPO, capture_output=True, text=True)
    assert done.stdout.split() == paths
