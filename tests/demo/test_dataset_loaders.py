"""ARCTIC and OakInk2 loaders on tiny sequences written in the data sets' own on-disk layout.

Each fixture writes the files a real download holds (same names, dict keys,
dtypes and units: ARCTIC's millimetre object translations and templates and
its `np.save`d dicts; OakInk2's pickled annotation with torch tensors), then
the tests check values that would be wrong if a convention were: units,
quaternions, joint orders, the articulation, the y-up world, resampling.
"""

import json
import pickle

import numpy as np
import pytest

from wbm.demo.datasets import DatasetFormatError, load_arctic_sequence, load_oakink2_sequence
from wbm.demo.datasets.files import load_npy, load_pickle, read_mesh_vertices
from wbm.demo.datasets.mano import (
    SMPLX21_TO_KEYPOINTS,
    ManoParams,
    approx_mano_keypoints,
    rest_skeleton,
    wrist_frame_from_keypoints,
)
from wbm.demo.format import LEFT, RIGHT, load_demo, save_demo, validate_demo
from wbm.demo.hand_model import adult_hand, keypoints_local
from wbm.demo.synth import wrist_quat_from
from wbm.math import quat_angle_between, quat_rotate_inv, quat_to_matrix, transform_point

# ---------------------------------------------------------------------------
# ARCTIC

ARCTIC_T = 7
ARCTIC_ROT = np.array([0.0, 0.0, np.pi / 2])  # object global rotation (axis-angle): 90 deg about z
ARCTIC_TRANS_MM = np.array([500.0, 200.0, 800.0])
ARCTIC_ARTI = np.linspace(0.0, 0.3, ARCTIC_T)
# Template (mm, canonical frame): bottom slab x in [0, 200], top slab x in [-150, 0]; hinge axis z through the origin.
# The bottom is wide enough that every probe of the right hand lies above its top face.
BOTTOM_MM = (np.array([0.0, -150.0, -20.0]), np.array([200.0, 150.0, 20.0]))
TOP_MM = (np.array([-150.0, -50.0, -20.0]), np.array([0.0, 50.0, 20.0]))
SMPLX_FROM_KEYPOINTS = np.argsort(SMPLX21_TO_KEYPOINTS)  # wbm order -> smplx order


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _box_corners(lo, hi) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _write_obj(path, verts) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += ["f 1 2 3", "f 2 4 3"]
    path.write_text("# tiny template\n" + "\n".join(lines) + "\n")


def _palm_down_hand(side: int, wrist_w, fingers_w=(1.0, 0.0, 0.0)) -> np.ndarray:
    """(21, 3) world keypoints of the flat wbm hand, palm down, fingers along `fingers_w`."""
    q = wrist_quat_from(np.asarray(fingers_w), [0.0, 0.0, -1.0])
    return np.asarray(transform_point(np.asarray(wrist_w, float), q, keypoints_local(np.zeros((5, 4)), side)))


def arctic_world_keypoints() -> np.ndarray:
    """(T, 2, 21, 3) wbm-order keypoints: the right hand lies 1 cm above the bottom part's top face, the left far away."""
    kp = np.zeros((ARCTIC_T, 2, 21, 3))
    for t in range(ARCTIC_T):
        kp[t, RIGHT] = _palm_down_hand(RIGHT, [0.40 + 0.002 * t, 0.30, 0.83])
        kp[t, LEFT] = _palm_down_hand(LEFT, [0.30, -0.30, 1.00])
    return kp


@pytest.fixture
def arctic_root(tmp_path):
    root = tmp_path / "arctic_data" / "data"
    raw = root / "raw_seqs" / "s01"
    raw.mkdir(parents=True)
    obj = np.zeros((ARCTIC_T, 7), dtype=np.float32)
    obj[:, 0] = ARCTIC_ARTI
    obj[:, 1:4] = ARCTIC_ROT
    obj[:, 4:7] = ARCTIC_TRANS_MM
    np.save(raw / "box_grab_01.object.npy", obj)
    rng = np.random.default_rng(0)
    mano = {
        side: {
            "rot": rng.normal(size=(ARCTIC_T, 3)).astype(np.float32) * 0.1,
            "pose": rng.normal(size=(ARCTIC_T, 45)).astype(np.float32) * 0.1,
            "trans": rng.normal(size=(ARCTIC_T, 3)).astype(np.float32) * 0.1,
            "shape": rng.normal(size=10).astype(np.float32),
            "fitting_err": np.zeros(ARCTIC_T, dtype=np.float32),
        }
        for side in ("right", "left")
    }
    np.save(raw / "box_grab_01.mano.npy", mano)
    kp = arctic_world_keypoints()
    proc = root / "processed_seqs" / "s01"
    proc.mkdir(parents=True)
    world = {
        "joints.right": kp[:, RIGHT][:, SMPLX_FROM_KEYPOINTS].astype(np.float32),
        "joints.left": kp[:, LEFT][:, SMPLX_FROM_KEYPOINTS].astype(np.float32),
        "rot_r": mano["right"]["rot"],
        "rot_l": mano["left"]["rot"],
        "obj_rot": obj[:, 1:4],
    }
    np.save(proc / "box_grab_01.npy", {"world_coord": world, "cam_coord": {}, "2d": {}, "bbox": np.zeros((ARCTIC_T, 10, 3)), "params": {}})
    tmpl = root / "meta" / "object_vtemplates" / "box"
    tmpl.mkdir(parents=True)
    verts = np.concatenate([_box_corners(*BOTTOM_MM), _box_corners(*TOP_MM)])
    _write_obj(tmpl / "mesh.obj", verts)
    (tmpl / "parts.json").write_text(json.dumps([0] * 8 + [1] * 8))
    return root


def test_arctic_units_rotation_articulation_and_joint_order(arctic_root):
    demo = load_arctic_sequence(arctic_root, "s01", "box_grab_01")
    validate_demo(demo)
    assert demo.fps == 30.0 and demo.num_frames == ARCTIC_T and demo.num_parts == 2
    assert [p.name for p in demo.parts()] == ["bottom", "top"]
    # Millimetre template -> metre boxes.
    np.testing.assert_allclose(demo.parts()[0].size, (0.1, 0.15, 0.02), atol=1e-9)
    np.testing.assert_allclose(demo.parts()[1].size, (0.075, 0.05, 0.02), atol=1e-9)
    # Millimetre translation -> metres; 90 deg about z maps the bottom centre (0.1, 0, 0) to +y.
    np.testing.assert_allclose(demo.object_pos[:, 0], np.tile([0.5, 0.3, 0.8], (ARCTIC_T, 1)), atol=1e-6)
    expected_q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    assert np.all(quat_angle_between(demo.object_quat[:, 0], expected_q) < 1e-6)
    # The top turns about the canonical -z axis through the canonical origin by the articulation angle.
    t = ARCTIC_T - 1
    a = ARCTIC_ARTI[t]
    R = _rz(np.pi / 2) @ _rz(-a)
    np.testing.assert_allclose(demo.object_pos[t, 1], R @ np.array([-0.075, 0.0, 0.0]) + ARCTIC_TRANS_MM / 1000, atol=1e-6)
    np.testing.assert_allclose(quat_to_matrix(demo.object_quat[t, 1]), R, atol=1e-6)
    np.testing.assert_allclose(demo.articulation[:, 0], ARCTIC_ARTI, atol=1e-6)
    lo, hi = demo.objects[0].hinges[0].range
    assert lo < 0.0 and hi > ARCTIC_ARTI.max()
    # smplx joint order in the file -> MANO_KEYPOINTS in the demo; the wrist frame follows wbm's convention.
    kp = arctic_world_keypoints()
    np.testing.assert_allclose(demo.keypoints, kp, atol=1e-6)
    np.testing.assert_allclose(demo.wrist_pos, kp[:, :, 0], atol=1e-6)
    palm_down = wrist_quat_from([1.0, 0.0, 0.0], [0.0, 0.0, -1.0])
    assert np.all(quat_angle_between(demo.wrist_quat, palm_down) < 0.05)  # wbm's hand: middle MCP 1.8 deg off x
    # The right hand rests on the bottom part's top face; the left touches nothing.
    assert demo.contact_mask[:, RIGHT, 0].any() and not demo.contact_mask[:, LEFT].any()
    n = demo.contact_normal[demo.contact_mask]
    np.testing.assert_allclose(n, np.tile([0.0, 0.0, -1.0], (len(n), 1)), atol=1e-6)  # part frame: into the top face
    assert demo.dataset == "ARCTIC" and "non-commercial" in demo.license
    assert demo.metadata["object"] == "box" and demo.metadata["source_frames"] == [0, ARCTIC_T]


def test_arctic_resamples_and_round_trips(arctic_root, tmp_path):
    src = load_arctic_sequence(arctic_root, "s01", "box_grab_01")
    demo = load_arctic_sequence(arctic_root, "s01", "box_grab_01", fps=20.0, table_height="auto")
    assert demo.fps == 20.0 and demo.num_frames == 5  # 6 frames of 1/30 s = 0.2 s -> 4 steps of 1/20 s
    # Frame 1 at 20 fps is t = 0.05 s, halfway between source frames 1 and 2.
    np.testing.assert_allclose(demo.keypoints[1], 0.5 * (src.keypoints[1] + src.keypoints[2]), atol=1e-9)
    np.testing.assert_allclose(demo.articulation[1], 0.5 * (src.articulation[1] + src.articulation[2]), atol=1e-9)
    assert demo.table_height == pytest.approx(0.78)  # the bottom slab's lowest face
    path = tmp_path / "arctic.npz"
    save_demo(demo, path)
    back = load_demo(path)
    for f in ("keypoints", "wrist_pos", "wrist_quat", "object_pos", "object_quat", "articulation"):
        np.testing.assert_allclose(getattr(back, f), getattr(demo, f), atol=1e-5, err_msg=f)
    np.testing.assert_array_equal(back.contact_mask, demo.contact_mask)
    assert back.objects == demo.objects and back.metadata == demo.metadata and back.fps == 20.0
    crop = load_arctic_sequence(arctic_root, "s01", "box_grab_01", frames=(2, 6))
    assert crop.metadata["source_frames"] == [2, 6]
    np.testing.assert_allclose(crop.keypoints, src.keypoints[2:6], atol=1e-12)


def test_arctic_mano_fn_gets_the_raw_parameters(arctic_root, tmp_path):
    seen = {}

    def fake_mano(p: ManoParams) -> np.ndarray:
        seen[p.side] = p
        return arctic_world_keypoints()[:, p.side]

    (arctic_root / "processed_seqs" / "s01" / "box_grab_01.npy").unlink()
    with pytest.raises(DatasetFormatError, match=r"box_grab_01\.npy: no such file.*mano_fn"):
        load_arctic_sequence(arctic_root, "s01", "box_grab_01")
    demo = load_arctic_sequence(arctic_root, "s01", "box_grab_01", mano_fn=fake_mano)
    mano = load_npy(arctic_root / "raw_seqs" / "s01" / "box_grab_01.mano.npy", "mano params")
    p = seen[RIGHT]
    np.testing.assert_allclose(p.pose_rotvec[:, 0], mano["right"]["rot"], atol=1e-7)
    np.testing.assert_allclose(p.pose_rotvec[:, 1:].reshape(ARCTIC_T, 45), mano["right"]["pose"], atol=1e-7)
    np.testing.assert_allclose(p.betas, np.tile(mano["right"]["shape"], (ARCTIC_T, 1)), atol=1e-7)
    assert p.flat_hand_mean is False and p.center_joint is None and seen[LEFT].side == LEFT
    np.testing.assert_allclose(demo.keypoints, arctic_world_keypoints(), atol=1e-9)


def test_arctic_bad_input_names_file_and_field(arctic_root):
    raw = arctic_root / "raw_seqs" / "s01"
    good = np.load(raw / "box_grab_01.object.npy")
    np.save(raw / "box_grab_01.object.npy", good[:, :6])
    with pytest.raises(DatasetFormatError, match=r"box_grab_01\.object\.npy: field 'object params' has shape \(7, 6\).*\(T, 7\)"):
        load_arctic_sequence(arctic_root, "s01", "box_grab_01")
    metres = good.copy()
    metres[:, 4:7] /= 1000.0
    np.save(raw / "box_grab_01.object.npy", metres)
    with pytest.raises(DatasetFormatError, match=r"object\.npy: field 'translation'.*millimetres.*metres"):
        load_arctic_sequence(arctic_root, "s01", "box_grab_01")
    np.save(raw / "box_grab_01.object.npy", good)
    proc = arctic_root / "processed_seqs" / "s01" / "box_grab_01.npy"
    d = load_npy(proc, "processed sequence")
    d["world_coord"]["joints.right"] = d["world_coord"]["joints.right"][:, :20]
    np.save(proc, d)
    with pytest.raises(DatasetFormatError, match=r"box_grab_01\.npy: field 'world_coord/joints\.right' has shape \(7, 20, 3\)"):
        load_arctic_sequence(arctic_root, "s01", "box_grab_01")
    (arctic_root / "meta" / "object_vtemplates" / "box" / "parts.json").write_text(json.dumps([0] * 8))
    d["world_coord"]["joints.right"] = d["world_coord"]["joints.left"]
    np.save(proc, d)
    with pytest.raises(DatasetFormatError, match=r"parts\.json: field 'parts' has shape \(8,\).*16 entries"):
        load_arctic_sequence(arctic_root, "s01", "box_grab_01")
    with pytest.raises(DatasetFormatError, match=r"s02/box_grab_01\.object\.npy: no such file"):
        load_arctic_sequence(arctic_root, "s02", "box_grab_01")


def test_arctic_template_in_metres_is_refused(arctic_root):
    from wbm.demo.datasets.files import read_mesh_vertices

    mesh = arctic_root / "meta" / "object_vtemplates" / "box" / "mesh.obj"
    _write_obj(mesh, read_mesh_vertices(mesh) / 1000.0)  # a template exported in metres
    with pytest.raises(DatasetFormatError, match=r"mesh\.obj: field 'vertices' spans .*ARCTIC templates are in millimetres"):
        load_arctic_sequence(arctic_root, "s01", "box_grab_01")


# ---------------------------------------------------------------------------
# MANO approximation (no MANO model)


def test_approx_mano_wrist_and_flexion_follow_mano_conventions():
    T = 2
    for side, flex_sign in ((RIGHT, 1.0), (LEFT, -1.0)):
        rv = np.zeros((T, 16, 3))
        rv[1, 1] = [0.0, 0.0, flex_sign * np.pi / 2]  # frame 1: index MCP (MANO joint 1) flexed 90 deg about MANO z
        tsl = np.array([[0.1, 0.2, 0.3], [0.1, 0.2, 0.3]])
        kp, wq = approx_mano_keypoints(ManoParams(side, rv, np.zeros((T, 10)), tsl, flat_hand_mean=True, center_joint=0))
        np.testing.assert_allclose(kp[:, 0], tsl, atol=1e-12)  # wrist joint at the translation
        # Zero global rotation: MANO's canonical frame, where fingers point -x (right) / +x (left) and the back is +y.
        axes = quat_to_matrix(wq[0])
        np.testing.assert_allclose(axes[:, 0], [-1.0 if side == RIGHT else 1.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(axes[:, 2], [0.0, 1.0, 0.0], atol=1e-12)
        local = quat_rotate_inv(wq[:, None], kp - kp[:, :1])  # wrist frame
        np.testing.assert_allclose(local[0], keypoints_local(np.zeros((5, 4)), side), atol=1e-12)
        # The flexed index bends toward the palm (-z of the wrist frame) by the whole proximal bone.
        s = adult_hand().rest_spread[1] * (1.0 if side == RIGHT else -1.0)
        np.testing.assert_allclose(local[1, 6] - local[1, 5], 0.044 * np.array([0.0, np.sin(s), -np.cos(s)]), atol=1e-12)
        np.testing.assert_allclose(local[1, 9:], local[0, 9:], atol=1e-12)  # other fingers untouched
        np.testing.assert_allclose(wrist_frame_from_keypoints(rest_skeleton(side), side), wrist_frame_from_keypoints(kp[0] - tsl[0], side))
    with pytest.raises(ValueError, match="MANO template"):
        approx_mano_keypoints(ManoParams(RIGHT, rv, np.zeros((T, 10)), tsl, flat_hand_mean=True, center_joint=None))


# ---------------------------------------------------------------------------
# OakInk2

OI2_SEQ = "scene_01__A001++seq__0b3d183d6b2e90eefd66__2023-04-27-20-38-16"
OI2_FIDS = list(range(100, 113))  # 13 MoCap frames at 120 fps
BOX_ID, CUP_ID = "O02@0038@00001", "C12001"
BOX_HALF = np.array([0.09, 0.03, 0.07])  # distinct extents: the OBB axes are then unique
BOX_POS_Y_UP = np.array([0.4, 0.04, 0.1])
BOX_YAW = 0.3  # rad about the stored (y-up) vertical
WRIST_Y_UP = np.array([0.5, 0.08, 0.1])  # right wrist: fingers (-x) over the box, 1 cm above its top face


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _transf(R, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = R, t
    return m


def _write_binary_ply(path, verts) -> None:
    head = (
        f"ply\nformat binary_little_endian 1.0\ncomment tiny\nelement vertex {len(verts)}\n"
        "property float x\nproperty float y\nproperty float z\nproperty uchar red\n"
        "element face 0\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rec = np.zeros(len(verts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1")])
    rec["x"], rec["y"], rec["z"] = verts[:, 0], verts[:, 1], verts[:, 2]
    path.write_bytes(head.encode() + rec.tobytes())


def oakink2_anno() -> dict:
    torch = pytest.importorskip("torch")
    raw_mano, box_tf, cup_tf = {}, {}, {}
    for i, fid in enumerate(OI2_FIDS):
        ident = torch.zeros(1, 16, 4)
        ident[..., 0] = 1.0
        raw_mano[fid] = {
            "rh__pose_coeffs": ident.clone(),
            "lh__pose_coeffs": ident.clone(),
            "rh__tsl": torch.tensor(np.array([WRIST_Y_UP + [0.001 * i, 0.0, 0.0]]), dtype=torch.float32),
            "lh__tsl": torch.tensor([[-0.3, 0.3, 0.4]]),
            "rh__betas": torch.zeros(1, 10),
            "lh__betas": torch.zeros(1, 10),
        }
        box_tf[fid] = _transf(_ry(BOX_YAW), BOX_POS_Y_UP)
        cup_tf[fid] = _transf(np.eye(3), [-0.4, 0.05, -0.3])
    return {
        "cam_def": {"000": "allocentric_top"},
        "cam_selection": ["allocentric_top"],
        "frame_id_list": OI2_FIDS[::4],
        "mocap_frame_id_list": OI2_FIDS,
        "obj_list": [BOX_ID, CUP_ID],
        "obj_transf": {BOX_ID: box_tf, CUP_ID: cup_tf},
        "raw_smplx": {},
        "raw_mano": raw_mano,
    }


@pytest.fixture
def oakink2_root(tmp_path):
    root = tmp_path / "OakInk2"
    (root / "anno_preview").mkdir(parents=True)
    with open(root / "anno_preview" / f"{OI2_SEQ}.pkl", "wb") as f:
        pickle.dump(oakink2_anno(), f)
    box_dir = root / "object_repair" / "align_ds" / BOX_ID
    box_dir.mkdir(parents=True)
    _write_obj(box_dir / "model.obj", _box_corners(-BOX_HALF, BOX_HALF))
    cup_dir = root / "object_raw" / "align_ds" / CUP_ID  # only in object_raw: the loader falls back to it
    cup_dir.mkdir(parents=True)
    _write_binary_ply(cup_dir / "model.ply", _box_corners(np.array([-0.03, 0.0, -0.025]), np.array([0.03, 0.1, 0.025])))
    (root / "object_repair" / "obj_desc.json").write_text(json.dumps({BOX_ID: {"obj_id": BOX_ID, "obj_name": "box"}}))
    prog = root / "program" / "program_info"
    prog.mkdir(parents=True)
    info = {
        "(None, (100, 105))": {"primitive": "press_button", "obj_list": [BOX_ID], "interaction_mode": "rh_main",
                               "primitive_lh": None, "primitive_rh": "press_button", "obj_list_lh": None, "obj_list_rh": [BOX_ID]},
        "((104, 113), (106, 113))": {"primitive": "pour", "obj_list": [BOX_ID], "interaction_mode": "bh_main",
                                     "primitive_lh": "hold", "primitive_rh": "pour", "obj_list_lh": [BOX_ID], "obj_list_rh": [BOX_ID]},
    }  # fmt: skip
    (prog / f"{OI2_SEQ}.json").write_text(json.dumps(info))
    (root / "program" / "desc_info").mkdir()
    (root / "program" / "desc_info" / f"{OI2_SEQ}.json").write_text(json.dumps({"(None, (100, 105))": {"seg_desc": "press it"}}))
    return root


def test_oakink2_world_units_wrists_and_resampling(oakink2_root):
    demo = load_oakink2_sequence(oakink2_root, OI2_SEQ)
    validate_demo(demo)
    # 12 MoCap steps at 120 fps = 0.1 s -> 4 frames at 30 fps (every 4th MoCap frame).
    assert demo.fps == 30.0 and demo.num_frames == 4 and demo.metadata["source_fps"] == 120.0
    assert [o.name for o in demo.objects] == [BOX_ID, CUP_ID]
    # The stored y-up world is turned z up: (x, y, z) -> (x, -z, y).
    np.testing.assert_allclose(demo.object_pos[:, 0], np.tile([0.4, -0.1, 0.04], (4, 1)), atol=1e-6)
    R_expected = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]) @ _ry(BOX_YAW)
    R_demo = quat_to_matrix(demo.object_quat[0, 0])
    # The OBB's axes are the box's own up to sign/order: compare each demo axis with the closest expected one.
    assert np.all(np.abs(np.abs(R_demo.T @ R_expected).max(axis=1) - 1.0) < 1e-6)
    assert sorted(demo.parts()[0].size) == pytest.approx(sorted(BOX_HALF))
    # The cup came from the binary .ply in object_raw; its centre is 5 cm above its mesh origin (stored y).
    np.testing.assert_allclose(demo.object_pos[0, 1], [-0.4, 0.3, 0.05 + 0.05], atol=1e-6)
    # Right wrist: tsl, resampled (frame 1 = MoCap frame 104, 4 mm along x), in the turned world.
    np.testing.assert_allclose(demo.wrist_pos[1, RIGHT], [0.5 + 0.004, -0.1, 0.08], atol=1e-6)
    # Identity global rotation: MANO right hand, fingers -x, back of the hand up (+y stored = +z here).
    axes = quat_to_matrix(demo.wrist_quat[:, RIGHT])
    np.testing.assert_allclose(axes[:, :, 0], np.tile([-1.0, 0.0, 0.0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(axes[:, :, 2], np.tile([0.0, 0.0, 1.0], (4, 1)), atol=1e-6)
    # Flat fingers 1 cm above the box top: the right hand touches the box, the left (far away) nothing.
    assert demo.contact_mask[:, RIGHT, 0].any() and not demo.contact_mask[:, LEFT].any()
    assert np.all(demo.keypoints[:, RIGHT, :, 2] == pytest.approx(0.08, abs=3e-3))  # thumb CMC 2 mm palmar
    assert demo.metadata["object_names"] == {BOX_ID: "box", CUP_ID: CUP_ID}
    assert demo.metadata["segments"][0]["description"] == "press it" and "approximate" in demo.metadata["keypoints"]


def test_oakink2_segment_round_trip_and_mano_fn(oakink2_root, tmp_path):
    seen = {}

    def mano_fn(p: ManoParams) -> np.ndarray:
        seen[p.side] = p
        return approx_mano_keypoints(p)[0]

    demo = load_oakink2_sequence(oakink2_root, OI2_SEQ.replace("++", "/"), segment=1, mano_fn=mano_fn, box_fit="aabb")
    # Segment 1 spans MoCap frames [104, 113): 8 steps at 120 fps -> 3 frames at 30 fps; only its object.
    assert demo.num_frames == 3 and demo.metadata["source_frames"] == [104, 113]
    assert demo.metadata["task"] == "pour" and demo.metadata["segment"]["rh"] == [106, 113]
    assert [o.name for o in demo.objects] == [BOX_ID]
    assert demo.parts()[0].size == pytest.approx(tuple(BOX_HALF))
    p = seen[RIGHT]
    assert p.flat_hand_mean and p.center_joint == 0 and p.pose_rotvec.shape == (9, 16, 3)
    np.testing.assert_allclose(p.transl[0], WRIST_Y_UP + [0.004, 0.0, 0.0], atol=1e-6)
    path = tmp_path / "oi2.npz"
    save_demo(demo, path)
    back = load_demo(path)
    np.testing.assert_allclose(back.keypoints, demo.keypoints, atol=1e-5)
    assert back.objects == demo.objects and back.metadata == demo.metadata


def test_oakink2_bad_input_names_file_and_field(oakink2_root):
    torch = pytest.importorskip("torch")
    anno_path = oakink2_root / "anno_preview" / f"{OI2_SEQ}.pkl"

    def write(anno):
        with open(anno_path, "wb") as f:
            pickle.dump(anno, f)

    anno = oakink2_anno()
    anno["raw_mano"][103]["rh__pose_coeffs"] = torch.zeros(1, 15, 4)
    write(anno)
    with pytest.raises(DatasetFormatError, match=r"\.pkl: field 'raw_mano/103/rh__pose_coeffs' has shape \(1, 15, 4\).*64 numbers"):
        load_oakink2_sequence(oakink2_root, OI2_SEQ)
    anno = oakink2_anno()
    anno["raw_mano"][101]["lh__pose_coeffs"] *= 2.0
    write(anno)
    with pytest.raises(DatasetFormatError, match=r"field 'raw_mano/101/lh__pose_coeffs' joint 0 has norm 2\.0000.*unit wxyz"):
        load_oakink2_sequence(oakink2_root, OI2_SEQ)
    anno = oakink2_anno()
    for fid in OI2_FIDS:
        anno["raw_mano"][fid]["rh__tsl"] = anno["raw_mano"][fid]["rh__tsl"] * 1000.0
    write(anno)
    with pytest.raises(DatasetFormatError, match=r"field 'raw_mano/\*/rh__tsl'.*expected metres"):
        load_oakink2_sequence(oakink2_root, OI2_SEQ)
    anno = oakink2_anno()
    anno["mocap_frame_id_list"] = OI2_FIDS[:5] + OI2_FIDS[6:]
    write(anno)
    with pytest.raises(DatasetFormatError, match=r"field 'mocap_frame_id_list' is not evenly spaced"):
        load_oakink2_sequence(oakink2_root, OI2_SEQ)
    anno = oakink2_anno()
    anno["obj_transf"][BOX_ID][107] = 2.0 * anno["obj_transf"][BOX_ID][107]
    write(anno)
    with pytest.raises(DatasetFormatError, match=rf"field 'obj_transf/{BOX_ID}' at index \(7,\) is not a rotation"):
        load_oakink2_sequence(oakink2_root, OI2_SEQ)
    with pytest.raises(DatasetFormatError, match=r"anno_preview/nope\.pkl: no such file"):
        load_oakink2_sequence(oakink2_root, "nope")
    write(oakink2_anno())
    with pytest.raises(DatasetFormatError, match=r"OakInk2 .*\.pkl\): no hand keypoint comes within 0\.02 m of any object part"):
        load_oakink2_sequence(oakink2_root, OI2_SEQ, objects=[CUP_ID])  # the hands never come near the cup


def test_pickles_outside_the_allow_list_are_refused(tmp_path):
    import datetime

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"raw_mano": datetime.date(2024, 1, 1)}))
    with pytest.raises(DatasetFormatError, match=r"evil\.pkl: the pickle names 'datetime\.date'.*refusing"):
        load_pickle(path)


def test_mesh_readers(tmp_path):
    verts = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [-1.0, 0.5, 0.25]])
    _write_obj(tmp_path / "m.obj", verts)
    np.testing.assert_allclose(read_mesh_vertices(tmp_path / "m.obj"), verts)
    _write_binary_ply(tmp_path / "m.ply", verts)
    np.testing.assert_allclose(read_mesh_vertices(tmp_path / "m.ply"), verts)
    ascii_head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    (tmp_path / "a.ply").write_text(ascii_head + "\n".join(" ".join(map(str, v)) for v in verts) + "\n")
    np.testing.assert_allclose(read_mesh_vertices(tmp_path / "a.ply"), verts)
    (tmp_path / "short.ply").write_bytes((tmp_path / "m.ply").read_bytes()[:-5])
    with pytest.raises(DatasetFormatError, match=r"short\.ply: element 'vertex' has \d+ bytes, expected 39"):
        read_mesh_vertices(tmp_path / "short.ply")
    (tmp_path / "bad.obj").write_text("v 1 2\n")
    with pytest.raises(DatasetFormatError, match=r"bad\.obj: line 1 'v'"):
        read_mesh_vertices(tmp_path / "bad.obj")


# ---------------------------------------------------------------------------
# `wbm data import-arctic` / `import-oakink2` (the command dataclasses, parsed by tyro as the CLI does)


def exact_fingers(p: ManoParams) -> np.ndarray:
    """A stand-in ManoFn for the --mano-fn import path."""
    return approx_mano_keypoints(p)[0] + np.array([0.0, 0.0, 0.001])


def test_import_commands_write_valid_demos(arctic_root, oakink2_root, tmp_path, monkeypatch, capsys):
    import tyro

    from wbm.commands.data import ImportArctic, ImportOakInk2

    monkeypatch.chdir(tmp_path)
    tyro.cli(ImportArctic, args=[str(arctic_root), "--subject", "s01", "--sequence", "box_grab_01", "--fps", "15", "--auto-table"]).run()
    demo = load_demo(tmp_path / "runs" / "demos" / "arctic_s01_box_grab_01.npz")  # default outputs go under runs/
    assert demo.fps == 15.0 and demo.num_frames == 4 and demo.table_height == pytest.approx(0.78)
    np.testing.assert_allclose(demo.keypoints, arctic_world_keypoints()[::2], atol=1e-6)
    out = tmp_path / "seg0.npz"
    args = [str(oakink2_root), OI2_SEQ, "--segment", "0", "--out", str(out), "--mano-fn", f"{__name__}:exact_fingers"]
    tyro.cli(ImportOakInk2, args=args).run()
    demo = load_demo(out)
    assert demo.metadata["task"] == "press_button" and demo.metadata["source_frames"] == [100, 105]
    assert demo.metadata["keypoints"].startswith("MANO parameters through the user's mano_fn")
    assert "wrote" in capsys.readouterr().out
