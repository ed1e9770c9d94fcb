import numpy as np
import pytest

from wbm.fileio import atomic_path, atomic_savez, atomic_write_json


def test_atomic_savez_round_trip_and_no_temp_left(tmp_path):
    p = tmp_path / "sub" / "a.npz"
    atomic_savez(p, {"x": np.arange(3), "name": np.asarray("hello")})
    with np.load(p, allow_pickle=False) as z:
        assert z["x"].tolist() == [0, 1, 2] and str(z["name"]) == "hello"
    assert sorted(f.name for f in p.parent.iterdir()) == ["a.npz"]
    assert p.stat().st_mode & 0o044 == 0o044  # readable by others, not mkstemp's 0600


def test_failed_write_leaves_old_file_untouched(tmp_path):
    p = tmp_path / "c.json"
    atomic_write_json(p, {"v": 1})
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("crash mid-write")
    assert p.read_text().strip().startswith("{") and '"v": 1' in p.read_text()
    assert sorted(f.name for f in tmp_path.iterdir()) == ["c.json"]


def test_object_arrays_are_refused(tmp_path):
    with pytest.raises(TypeError, match="dtype object"):
        atomic_savez(tmp_path / "b.npz", {"bad": np.array([{"a": 1}], dtype=object)})


def test_a_folder_or_a_path_under_a_file_is_refused_naming_the_target(tmp_path):
    (tmp_path / "dir").mkdir()
    with pytest.raises(IsADirectoryError) as e:
        atomic_write_json(tmp_path / "dir", {"v": 1})
    assert e.value.filename == str(tmp_path / "dir")
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError) as e:
        atomic_write_json(tmp_path / "file" / "a.json", {"v": 1})
    assert e.value.filename == str(tmp_path / "file" / "a.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "file"]


def test_a_read_only_file_system_is_reported_with_the_users_path(tmp_path, monkeypatch):
    """The error names `out/p.plan.npz`, not the hidden temp file (`.p.plan.npz.kyyhv474.npz`)."""
    import errno
    import tempfile

    def read_only(prefix="", suffix="", dir=None):  # what mkstemp raises on a read-only mount
        raise OSError(errno.EROFS, "Read-only file system", f"{dir}/{prefix}kyyhv474{suffix}")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    out = tmp_path / "out"
    with pytest.raises(OSError) as e:
        atomic_savez(out / "p.plan.npz", {"x": np.zeros(2)})
    assert (e.value.errno, e.value.filename) == (errno.EROFS, str(out / "p.plan.npz")), e.value


def test_npz_arrays_read_as_numpy_reads_them(tmp_path):
    """`read_npz_of_format` parses the arrays' headers itself (`fileio._read_plain_npy`): every dtype, shape and memory
    order comes back as `np.load` gives it (writable), and what it does not parse (an object array) still fails
    with the field named."""
    from wbm.fileio import read_npz_of_format

    arrays = {
        "format": np.array("wbm.test"), "f8": np.arange(12.0).reshape(2, 3, 2), "f4_big": np.arange(5, dtype=">f4"),
        "flag": np.array([True, False]), "names": np.array(["a", "bcd"]), "scalar": np.array(7),
        "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)), "empty": np.zeros((0, 3)), "one": np.ones((1,)),
        "wide": np.zeros((2, 30, 4, 1), dtype=np.int16),
    }
    for compressed in (True, False):
        path = tmp_path / f"a{compressed}.npz"
        (np.savez_compressed if compressed else np.savez)(path, **arrays)
        got = read_npz_of_format(path, "wbm.test")
        with np.load(path) as z:
            assert set(got) == set(z.files)
            for k in z.files:
                a, b = z[k], got[k]
                assert (a.dtype, a.shape, a.flags.f_contiguous, a.flags.c_contiguous) == \
                       (b.dtype, b.shape, b.flags.f_contiguous, b.flags.c_contiguous), k
                assert np.array_equal(a, b) and b.flags.writeable, k
    bad = tmp_path / "obj.npz"
    np.savez(bad, format=np.array("wbm.test"), things=np.array([{}, 1], dtype=object))
    with pytest.raises(ValueError, match="field 'things' holds object arrays"):
        read_npz_of_format(bad, "wbm.test")
