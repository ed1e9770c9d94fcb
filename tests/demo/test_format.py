"""demo.npz: round trip, validation of every malformed variant, resampling."""

import dataclasses

import numpy as np
import pytest

from wbm.demo.format import DemoFormatError, load_demo, resample_demo, save_demo, validate_demo
from wbm.math import quat_angle_between

from tests.demo.conftest import tiny_demo


def _raw(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _write_raw(path, raw):
    np.savez(path, **raw)


def test_round_trip(tmp_path):
    demo = tiny_demo()
    path = tmp_path / "d.npz"
    save_demo(demo, path)
    back = load_demo(path)
    for f in ("wrist_pos", "wrist_quat", "keypoints", "object_pos", "object_quat", "articulation"):
        np.testing.assert_allclose(getattr(back, f), getattr(demo, f), atol=1e-6, err_msg=f)
        assert getattr(back, f).dtype == np.float32
    np.testing.assert_array_equal(back.contact_mask, demo.contact_mask)
    m = demo.contact_mask[..., None]
    np.testing.assert_allclose(np.where(m, back.contact_pos, 0), np.where(m, demo.contact_pos, 0), atol=1e-6)
    np.testing.assert_array_equal(back.interaction, demo.interaction)
    assert back.objects == demo.objects
    assert back.fps == 30.0 and back.metadata == demo.metadata and back.table_height == 0.75
    assert (back.source, back.dataset, back.license) == ("test", "tiny", "CC0")
    # No temp files left behind; strings are stored as 0-d unicode arrays (no pickles).
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]
    raw = _raw(path)
    assert raw["format"].dtype.kind == "U" and raw["objects"].shape == ()


def test_shipped_demos_load(shipped_demos):
    for name, d in shipped_demos.items():
        assert d.metadata["task"] == name
        assert 3.0 <= d.duration <= 6.0 and d.fps == 30.0
        assert d.table_height == pytest.approx(0.75)
        assert d.contact_mask.any()


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "good.npz"
    save_demo(tiny_demo(), path)
    return path, _raw(path)


def _mutations():
    def drop(k):
        return lambda r: r.pop(k)

    def setk(k, f):
        return lambda r: r.__setitem__(k, f(r[k]))

    def nan_at(a):
        a = a.copy()
        a.flat[3] = np.nan
        return a

    def scale_quat(a):
        a = a.copy()
        a[2, 1] *= 1.5
        return a

    def cut_time(a):
        return a[:-1]

    return {
        "missing wrist_pos": (drop("wrist_pos"), "wrist_pos", "missing"),
        "missing objects": (drop("objects"), "objects", "missing"),
        "missing license": (drop("license"), "license", "missing"),
        "wrong keypoint shape": (setk("keypoints", lambda a: a[:, :, :20]), "keypoints", "expected (6, 2, 21, 3)"),
        "contact_pos without C axis": (setk("contact_pos", lambda a: a[:, :, :, 0]), "contact_pos", "expected"),
        "NaN wrist": (setk("wrist_pos", nan_at), "wrist_pos", "non-finite"),
        "inf keypoint": (setk("keypoints", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 7, np.inf, a)), "keypoints", "non-finite"),
        "non-unit wrist quat": (setk("wrist_quat", scale_quat), "wrist_quat", "unit"),
        "non-unit object quat": (setk("object_quat", scale_quat), "object_quat", "unit"),
        "T mismatch keypoints": (setk("keypoints", cut_time), "keypoints", "expected (6, 2, 21, 3)"),
        "T mismatch object_pos": (setk("object_pos", cut_time), "object_pos", "expected"),
        "T mismatch contact_mask": (setk("contact_mask", cut_time), "contact_mask", "expected"),
        "K mismatch": (setk("object_pos", lambda a: a[:, :2]), "object_pos", "K = 2"),
        "empty contacts": (setk("contact_mask", lambda a: np.zeros_like(a)), "contact_mask", "no contact"),
        "mask as float": (setk("contact_mask", lambda a: a.astype(np.float32)), "contact_mask", "expected bool"),
        "wrong format": (setk("format", lambda a: np.array("mano.demo")), "format", "not a demo (format wbm.demo)"),
        "wrong version": (setk("version", lambda a: np.array(2)), "version", "expected 1"),
        "fps zero": (setk("fps", lambda a: np.array(0.0)), "fps", "> 0"),
        "fps negative": (setk("fps", lambda a: np.array(-30.0)), "fps", "> 0"),
        "missing articulation": (drop("articulation"), "articulation", "missing"),
        "articulation inconsistent": (setk("articulation", lambda a: a + 0.3), "articulation", "disagrees"),
        "objects not json": (setk("objects", lambda a: np.array("{nope")), "objects", "JSON"),
        "time not monotone": (setk("time", lambda a: a[::-1].copy()), "time", "strictly increasing"),
        "unknown field": (lambda r: r.__setitem__("extra", np.zeros(3)), "extra", "not a field"),
        "non-unit normal": (setk("contact_normal", lambda a: a * 2.0), "contact_normal", "unit"),
        "metadata not object": (setk("metadata", lambda a: np.array("[1, 2]")), "metadata", "JSON object"),
        "interaction shape": (setk("interaction", lambda a: a[:, None]), "interaction", "expected (6,)"),
    }


@pytest.mark.parametrize("case", sorted(_mutations()))
def test_malformed_variants_raise_clear_errors(saved, tmp_path, case):
    _, raw = saved
    mutate, field, expect = _mutations()[case]
    raw = dict(raw)
    mutate(raw)
    bad = tmp_path / "bad.npz"
    _write_raw(bad, raw)
    with pytest.raises(DemoFormatError) as e:
        load_demo(bad)
    msg = str(e.value)
    assert str(bad) in msg, msg
    assert f"'{field}'" in msg, msg
    assert expect in msg, msg


def test_unreadable_files(tmp_path):
    with pytest.raises(DemoFormatError, match="no such file"):
        load_demo(tmp_path / "nope.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(DemoFormatError, match="junk.npz: not an npz file, not a demo"):
        load_demo(junk)
    pickled = tmp_path / "obj.npz"
    raw = _raw_from_tiny(tmp_path)
    raw["source"] = np.array([{"a": 1}], dtype=object)
    np.savez(pickled, **raw)
    with pytest.raises(DemoFormatError, match="obj.npz: field .source. holds object arrays, which wbm does not read"):
        load_demo(pickled)


def _raw_from_tiny(tmp_path):
    p = tmp_path / "t.npz"
    save_demo(tiny_demo(), p)
    return _raw(p)


def test_save_refuses_invalid_and_keeps_old_file(tmp_path):
    path = tmp_path / "d.npz"
    good = tiny_demo()
    save_demo(good, path)
    before = path.read_bytes()
    bad = dataclasses.replace(good, contact_mask=np.zeros_like(good.contact_mask))
    with pytest.raises(DemoFormatError, match="contact_mask"):
        save_demo(bad, path)
    assert path.read_bytes() == before


def test_validate_in_memory_names_where():
    d = tiny_demo()
    bad = dataclasses.replace(d, wrist_quat=d.wrist_quat * 0.5)
    with pytest.raises(DemoFormatError, match="mine: field 'wrist_quat' has norm 0.5"):
        validate_demo(bad, "mine")


def test_resample_keeps_duration_and_slerps():
    d = tiny_demo(T=31, hinged=True)
    r = resample_demo(d, 60.0)
    assert r.num_frames == 61 and r.fps == 60.0
    validate_demo(r, "resampled")  # child parts still follow the hinge exactly
    # Even output frames are the input frames; odd frames are slerp midpoints.
    np.testing.assert_allclose(r.object_quat[::2], d.object_quat, atol=1e-6)
    mid = r.object_quat[1::2, 0]
    a = np.asarray(quat_angle_between(d.object_quat[:-1, 0], mid))
    b = np.asarray(quat_angle_between(mid, d.object_quat[1:, 0]))
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(r.wrist_quat, axis=-1), 1.0, atol=1e-6)
    # Masks by the nearest frame: same number of contact frames per second (+-1 frame).
    assert abs(r.contact_mask[:, 1, 0, 0].sum() / 60.0 - d.contact_mask[:, 1, 0, 0].sum() / 30.0) <= 1.0 / 30.0
    down = resample_demo(d, 10.0)
    assert down.num_frames == 11
    np.testing.assert_allclose(down.wrist_pos, d.wrist_pos[::3], atol=1e-9)
    np.testing.assert_array_equal(down.contact_mask, d.contact_mask[::3])
