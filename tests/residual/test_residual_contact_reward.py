"""The contact reward is highest when the robot's contacts reproduce the human's wrench support.

Robot contacts are built from the demo's own human contacts at a grasp frame
of box_lift (both palms on the box), then shifted, turned or dropped; the
kernels are the ones the env calls (`robot_support`, `contact_reward_terms`).
"""

from __future__ import annotations

import numpy as np
import pytest

from wbm.residual.config import contact_reward_weights, sharpa_residual_config, weights_to_dict
from wbm.residual.sharpa_task import contact_reward_terms, robot_support

from residual_data import BOX_LIFT


def _grasp_frame(ref) -> int:
    both = ref.contact_mask.any(-1).all(axis=(1, 2))  # (T,) both hands touch the box
    frames = np.flatnonzero(both)
    assert frames.size, "box_lift has no frame where both hands touch the box"
    return int(frames[frames.size // 2])


def _terms(cfg, ref, f, pts, nrm, mask):
    sigma_r = robot_support(pts, nrm, mask, ref.basis, ref.part_rc, cfg.cone_mu, cfg.cone_edges)
    t = contact_reward_terms(cfg, ref.sigma_h[f], sigma_r, ref.contact_pos_p[f], ref.contact_mask[f], pts, mask)
    return {k: float(v) for k, v in t.items()}


def _total(terms, variant: str) -> float:
    w = weights_to_dict(contact_reward_weights(variant))
    return sum(w["w/" + k] * terms[k] for k in ("cws", "missed", "unintended", "force_closure", "position"))


def _rotate(v, axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + np.outer(v @ axis, axis).reshape(v.shape) * (1 - c)


def test_matching_contacts_score_highest(box_reference):
    ref = box_reference
    cfg = sharpa_residual_config(str(BOX_LIFT))
    f = _grasp_frame(ref)
    pts, nrm, mask = ref.contact_pos_p[f], ref.contact_normal_p[f], ref.contact_mask[f]  # (2, K, Ch, ...)
    exact = _terms(cfg, ref, f, pts, nrm, mask)
    # The human's own contacts reproduce its support exactly: perfect match, nothing missed.
    assert exact["cws"] == pytest.approx(1.0, abs=1e-5)
    assert exact["missed"] == pytest.approx(0.0, abs=1e-6)
    assert exact["unintended"] == 0.0
    assert exact["position"] == pytest.approx(1.0, abs=1e-4)  # the kernel floors distances at 1e-6 m

    shifted = _terms(cfg, ref, f, pts + np.array([0.0, 0.0, 0.04]), nrm, mask)  # 4 cm up the box faces
    turned = _terms(cfg, ref, f, pts, _rotate(nrm.reshape(-1, 3), [0.0, 0.0, 1.0], 0.6).reshape(nrm.shape), mask)
    half = mask.copy()
    half[1] = False  # the right hand lets go
    one_hand = _terms(cfg, ref, f, pts, nrm, half)
    # Only the 3 contacts nearest each palm's centroid: the same spot, a much smaller wrench hull
    # (little torque about the box), which the CWS reward sees and a contact count would not.
    central = np.zeros_like(mask)
    for h in range(2):
        m = mask[h, 0]
        c = pts[h, 0][m].mean(axis=0)
        d = np.where(m, np.linalg.norm(pts[h, 0] - c, axis=-1), np.inf)
        central[h, 0, np.argsort(d)[:3]] = True
    few = _terms(cfg, ref, f, pts, nrm, central)
    for name, t in (("shifted", shifted), ("turned", turned), ("one hand", one_hand), ("central", few)):
        assert t["cws"] < exact["cws"] - 0.05, name
        assert _total(t, "cws") < _total(exact, "cws") - 0.5, name
    assert one_hand["missed"] > 0.4  # a whole hand's directions are missed
    assert shifted["position"] < 0.6  # 4 cm shift: nearest contacts ~2 cm off on the dense sampling (sigma 3 cm)
    # The support is a max over the hull: every third contact of the dense human sampling spans
    # nearly the same wrench space, so the reward barely drops (it rewards the hull, not the count).
    thinned = _terms(cfg, ref, f, pts, nrm, mask & (np.arange(mask.shape[-1]) % 3 == 0))
    assert thinned["cws"] > 0.95


def test_unintended_contact_is_penalized(box_reference):
    ref = box_reference
    cfg = sharpa_residual_config(str(BOX_LIFT))
    # Frames where only the right hand touches the box: the robot's left hand also grabbing it is unintended.
    right_only = ref.contact_mask[:, 1].any(-1).all(-1) & ~ref.contact_mask[:, 0].any(-1).any(-1)
    if not right_only.any():
        # box_lift grasps with both hands together: build that frame from a grasp frame instead.
        f = _grasp_frame(ref)
        sigma_h = ref.sigma_h[f].copy()
        sigma_h[0] = 0.0
        human_mask = ref.contact_mask[f].copy()
        human_mask[0] = False
    else:
        f = int(np.flatnonzero(right_only)[0])
        sigma_h, human_mask = ref.sigma_h[f], ref.contact_mask[f]
    pts, nrm, mask = ref.contact_pos_p[f], ref.contact_normal_p[f], ref.contact_mask[f]
    sigma_r = robot_support(pts, nrm, mask, ref.basis, ref.part_rc, cfg.cone_mu, cfg.cone_edges)
    t = contact_reward_terms(cfg, sigma_h, sigma_r, ref.contact_pos_p[f], human_mask, pts, mask)
    # The left hand's one part (K = 1): 1 + its mean squared support, summed over hands (the release's).
    expected = (1.0 + float(np.mean(np.asarray(sigma_r)[0, 0] ** 2))) / ref.num_parts
    assert float(t["unintended"]) == pytest.approx(expected, rel=1e-5)
    assert float(t["unintended"]) > 1.0
