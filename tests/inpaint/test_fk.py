"""The torch FK against MuJoCo, and its hinge frames against finite differences."""

import mujoco
import numpy as np
import torch

from robots.g1_dex3 import constants as c
from robots.g1_dex3.model import compile_model, qpos_indices
from wbm.inpaint.fk import TorchFK
from wbm.inpaint.geometry import quat_to_matrix


def _random_poses(model, rng, n):
    rng_lim = np.array([model.jnt_range[model.joint(j).id] for j in c.BODY_JOINTS])
    q = rng.uniform(rng_lim[:, 0], rng_lim[:, 1], size=(n, len(c.BODY_JOINTS)))
    root_pos = rng.normal(size=(n, 3))
    root_quat = rng.normal(size=(n, 4))
    root_quat /= np.linalg.norm(root_quat, axis=1, keepdims=True)
    return root_pos, root_quat, q


def test_torch_fk_matches_mujoco_kinematics():
    model = compile_model("mjx")
    data = mujoco.MjData(model)
    fk = TorchFK()
    ids = [model.body(n).id for n in fk.body_names]
    root_pos, root_quat, q = _random_poses(model, np.random.default_rng(0), 8)
    dt = torch.float64
    pos, rot = fk(torch.as_tensor(root_pos, dtype=dt), quat_to_matrix(torch.as_tensor(root_quat, dtype=dt)), torch.as_tensor(q, dtype=dt))
    for k in range(len(q)):
        data.qpos[:] = model.qpos0
        data.qpos[:3], data.qpos[3:7] = root_pos[k], root_quat[k]
        data.qpos[qpos_indices(model, c.BODY_JOINTS)] = q[k]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(pos[k].numpy(), data.xpos[ids], atol=1e-9)
        np.testing.assert_allclose(rot[k].numpy(), data.xmat[ids].reshape(-1, 3, 3), atol=1e-9)
    assert set(c.WRIST_BODIES + c.FOOT_BODIES + c.PALM_BODIES) <= set(fk.body_names)
    assert not any("hand_thumb" in n or "hand_index" in n for n in fk.body_names)  # fingers are left out


def test_hinge_frames_give_the_jacobian_of_the_wrist():
    """axis x (x_wrist - anchor) per arm joint equals the finite-difference Jacobian."""
    fk = TorchFK()
    dt = torch.float64
    root_pos = torch.tensor([0.1, -0.2, 0.75], dtype=dt)
    root_rot = quat_to_matrix(torch.tensor([0.9, 0.1, -0.2, 0.3], dtype=dt))
    q = torch.as_tensor(np.random.default_rng(1).uniform(-0.5, 0.5, len(c.BODY_JOINTS)), dtype=dt)
    w = fk.tree.index("right_wrist_yaw_link")
    pos, rot = fk(root_pos, root_rot, q)
    anchors, axes = fk.joint_frames(pos, rot)
    chain = fk.chain("right_wrist_yaw_link")
    assert [c.BODY_JOINTS[j] for j in fk.chain_joint_indices("right_wrist_yaw_link")][-7:] == list(c.ARM_JOINTS_RIGHT)
    eps = 1e-6
    for k, j in zip(chain, fk.chain_joint_indices("right_wrist_yaw_link")):
        dq = q.clone()
        dq[j] += eps
        numeric = (fk(root_pos, root_rot, dq)[0][w] - pos[w]) / eps
        analytic = torch.linalg.cross(axes[k], pos[w] - anchors[k])
        np.testing.assert_allclose(analytic.numpy(), numeric.numpy(), atol=1e-5)


def test_a_subtree_gives_its_bodies_as_the_whole_tree():
    """`KinematicTree.subtree`: the pelvis-to-wrist paths only (18 of the 32 bodies), whose FK gives the wrists
    exactly as the whole tree."""
    fk = TorchFK()
    sub = TorchFK(fk.tree.subtree(c.WRIST_BODIES))
    assert len(sub.body_names) < len(fk.body_names) and sub.body_names[0] == fk.body_names[0]
    root_pos, root_quat, q = _random_poses(compile_model("mjx"), np.random.default_rng(2), 5)
    dt = torch.float64
    args = (torch.as_tensor(root_pos, dtype=dt), quat_to_matrix(torch.as_tensor(root_quat, dtype=dt)), torch.as_tensor(q, dtype=dt))
    (p_all, r_all), (p_sub, r_sub) = fk(*args), sub(*args)
    for name in c.WRIST_BODIES:
        i, j = fk.tree.index(name), sub.tree.index(name)
        torch.testing.assert_close(p_sub[:, j], p_all[:, i], rtol=0, atol=0)
        torch.testing.assert_close(r_sub[:, j], r_all[:, i], rtol=0, atol=0)
