import numpy as np
import pytest

from wbm.sim.rollout import Rollout, RolloutFormatError, load_rollout, save_rollout


def _rollout(e=2, t=5, j=3, k=1):
    rng = np.random.default_rng(0)
    q = np.zeros((e, t, 1, 4)); q[..., 0] = 1.0
    oq = np.zeros((e, t, k, 4)); oq[..., 0] = 1.0
    return Rollout(
        robot="g1_dex3", simulator="mujoco_c", fps=50.0, base_names=("pelvis",),
        base_pos=rng.normal(size=(e, t, 1, 3)), base_quat=q, joint_names=("a", "b", "c"),
        joint_pos=rng.normal(size=(e, t, j)), object_pos=rng.normal(size=(e, t, k, 3)), object_quat=oq,
        ref_object_pos=rng.normal(size=(e, t, k, 3)), ref_object_quat=oq,
        metrics={"reward": rng.normal(size=(e, t))}, summary={"success": 1.0}, metadata={"seed": 3},
    )


def test_round_trip(tmp_path):
    r = _rollout()
    save_rollout(r, tmp_path / "r.npz")
    back = load_rollout(tmp_path / "r.npz")
    np.testing.assert_allclose(back.joint_pos, r.joint_pos, atol=1e-6)
    np.testing.assert_allclose(back.metrics["reward"], r.metrics["reward"], atol=1e-6)
    assert back.summary == {"success": 1.0} and back.metadata == {"seed": 3}
    assert back.base_names == ("pelvis",) and back.num_episodes == 2 and back.num_frames == 5


def test_shape_errors_name_the_field(tmp_path):
    r = _rollout()
    bad = Rollout(**{**r.__dict__, "base_pos": np.zeros((2, 4, 1, 3))})
    with pytest.raises(RolloutFormatError, match="'base_pos' has shape"):
        save_rollout(bad, tmp_path / "r.npz")
    bad = Rollout(**{**r.__dict__, "metrics": {"x": np.zeros((2, 4))}})
    with pytest.raises(RolloutFormatError, match="metric_x"):
        save_rollout(bad, tmp_path / "r.npz")
    np.savez(tmp_path / "other.npz", format=np.asarray("wbm.motion"))
    with pytest.raises(RolloutFormatError, match=r"this is a G1 motion \(format wbm.motion\), not a rollout"):
        load_rollout(tmp_path / "other.npz")
