"""CWS matching, missed/unintended contact, force closure, contact position, and
their reduction in `contact_terms`: hand-computed values and properties."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wbm.rewards import contact as Cn
from wbm.rewards import wrench as W

SH = np.array([1.0, 0.5, 0.0, 0.0])
SR = np.array([0.8, 0.6, 0.0, 0.2])


def test_cws_reward_hand_computed():
    # under = max(0, 0.9 sh - sr) = [0.1, 0, 0, 0]; over = max(0, sr - 1.1 sh) = [0, 0.05, 0, 0.2]
    assert float(Cn.cws_reward(SH, SR)) == pytest.approx(math.exp(-(0.01 + 0.0025 + 0.04) / 0.1), rel=1e-5)
    # per direction: mean over the two human-active directions; the robot-only
    # direction 3 is not averaged in (that is `unintended`'s job, per part).
    per_dir = float(Cn.cws_reward(SH, SR, mode="per_direction"))
    assert per_dir == pytest.approx((math.exp(-0.1) + math.exp(-0.025)) / 2, rel=1e-5)
    # A missed direction counts 0 even though its kernel would be exp(-0.45^2 / 0.1) > 0.
    sr_missed = np.array([0.8, 0.0, 0.0, 0.2])
    assert float(Cn.cws_reward(SH, sr_missed, mode="per_direction")) == pytest.approx(math.exp(-0.1) / 2, rel=1e-5)
    # Within the +-beta band costs nothing.
    assert float(Cn.cws_reward(SH, SH * 1.09)) == pytest.approx(1.0)
    assert float(Cn.cws_reward(SH, SH * 0.91, mode="per_direction")) == pytest.approx(1.0)
    # Empty human side: 1 when the robot is empty too, else 0 (per direction).
    zero = np.zeros(4)
    assert float(Cn.cws_reward(zero, zero, mode="per_direction")) == 1.0
    assert float(Cn.cws_reward(zero, SR, mode="per_direction")) == 0.0
    with pytest.raises(ValueError, match="mode"):
        Cn.cws_reward(SH, SR, mode="l2")


def test_cws_reward_of_identical_supports_is_one_and_mismatch_is_lower():
    rng = np.random.default_rng(0)
    s = np.abs(rng.normal(size=(20, 512))) * (rng.random((20, 512)) < 0.6)
    for mode in ("paper", "per_direction"):
        np.testing.assert_allclose(Cn.cws_reward(s, s, mode=mode), 1.0, atol=1e-6)
        worse = np.asarray(Cn.cws_reward(s, 0.5 * s, mode=mode))
        assert np.all(worse < 1.0)


def test_missed_unintended_and_force_closure_hand_computed():
    assert float(Cn.missed_contact(SH, SR)) == 0.0
    assert float(Cn.missed_contact(SH, np.array([0.8, 0.0, 0.0, 0.2]))) == 0.5
    assert float(Cn.missed_contact(np.zeros(4), SR)) == 0.0  # nothing to miss
    # Human untouched, robot touching: 1 + mean(sr^2) = 1 + (0.04 + 0.16) / 4.
    assert float(Cn.unintended_contact(np.zeros(4), np.array([0.2, 0.0, 0.4, 0.0]))) == pytest.approx(1.05)
    assert float(Cn.unintended_contact(SH, SR)) == 0.0  # the human touches this part
    assert float(Cn.unintended_contact(np.zeros(4), np.full(4, 5e-4))) == 0.0  # below `active`
    assert float(Cn.force_closure_reward(np.array([0.005, 0.02, 0.5, 0.0]))) == 0.5


def test_contact_terms_reduction_hand_computed():
    # H = 2 hands, K = 2 parts, B = 4. The human's left hand touches part 0,
    # the right hand part 1; the robot's right hand also touches part 0.
    sh = np.zeros((2, 2, 4))
    sr = np.zeros((2, 2, 4))
    sh[0, 0], sr[0, 0] = SH, SR  # cws (per dir) = (e^-0.1 + e^-0.025) / 2, missed 0
    sh[1, 1], sr[1, 1] = SH, np.array([0.8, 0.0, 0.0, 0.2])  # cws = e^-0.1 / 2, missed 0.5
    sr[1, 0] = [0.2, 0.0, 0.4, 0.0]  # unintended: 1.05
    cfg = Cn.chord_contact_config()
    terms = Cn.contact_terms(sh, sr, cfg)
    cws00 = (math.exp(-0.1) + math.exp(-0.025)) / 2
    cws11 = math.exp(-0.1) / 2
    assert float(terms["cws"]) == pytest.approx((cws00 + cws11) / 2, rel=1e-5)
    assert float(terms["missed"]) == pytest.approx(0.25)
    assert float(terms["unintended"]) == pytest.approx(1.05 / 2)  # right hand: 1.05 over its K = 2 parts
    # Force closure of the union over hands, per part the human touches:
    # part 0 union = max(SR, [0.2, 0, 0.4, 0]) = [0.8, 0.6, 0.4, 0.2] -> 4/4
    # (neither hand alone holds all four); part 1 -> 2/4.
    assert float(terms["force_closure"]) == pytest.approx((1.0 + 0.5) / 2)
    total = float(Cn.weighted_contact_reward(terms, cfg))
    assert total == pytest.approx(10 * (cws00 + cws11) / 2 - 0.25 - 10 * 1.05 / 2, rel=1e-5)
    # Paper mode swaps only the kernel.
    paper = Cn.contact_terms(sh, sr, Cn.ContactRewardConfig(mode="paper"))
    expected = (float(Cn.cws_reward(SH, SR)) + float(Cn.cws_reward(SH, sr[1, 1]))) / 2
    assert float(paper["cws"]) == pytest.approx(expected, rel=1e-5)
    # No human contact at all: nothing to earn or miss; touching is penalized.
    none = Cn.contact_terms(np.zeros((2, 2, 4)), sr, cfg)
    assert float(none["cws"]) == 0.0 and float(none["missed"]) == 0.0 and float(none["force_closure"]) == 0.0
    assert float(none["unintended"]) > 0.0
    fc_cfg = Cn.force_closure_contact_config()
    assert fc_cfg.weight_cws == 0.0 and fc_cfg.weight_force_closure > 0.0


def test_unintended_contact_sums_over_hands_as_the_release():
    # The release: per hand, wrongly touched parts / parts + mean squared support, summed over hands.
    # Human: nothing on part 1; the robot's two hands both touch it (and part 0, which the human holds).
    K, B = 2, 4
    sh = np.zeros((2, K, B))
    sh[:, 0] = SH
    sr = np.zeros((2, K, B))
    sr[:, 0] = SH
    sr[0, 1] = [0.2, 0.0, 0.4, 0.0]  # mean square 0.05
    sr[1, 1] = [0.0, 0.6, 0.0, 0.0]  # mean square 0.09
    terms = Cn.contact_terms(sh, sr, Cn.chord_contact_config())
    per_hand = [(1 + 0.05) / K, (1 + 0.09) / K]
    assert float(terms["unintended"]) == pytest.approx(sum(per_hand), rel=1e-5)  # the pair mean gave half: 0.535
    # One hand alone costs that hand's share, so the second hand doubles the penalty.
    sr[1, 1] = 0.0
    assert float(Cn.contact_terms(sh, sr, Cn.chord_contact_config())["unintended"]) == pytest.approx(per_hand[0], rel=1e-5)


def test_contact_terms_batched_jit_vmap_and_numpy():
    rng = np.random.default_rng(1)
    sh = np.abs(rng.normal(size=(5, 2, 3, 64))) * (rng.random((5, 2, 3, 1)) < 0.6)
    sr = np.abs(rng.normal(size=(5, 2, 3, 64))) * (rng.random((5, 2, 3, 1)) < 0.6)
    cfg = Cn.chord_contact_config()
    batched = Cn.contact_terms(sh, sr, cfg)
    looped = [Cn.contact_terms(sh[i], sr[i], cfg) for i in range(5)]
    mapped = jax.vmap(lambda a, b: Cn.contact_terms(a, b, cfg))(jnp.asarray(sh), jnp.asarray(sr))
    eager = Cn.contact_terms.__wrapped__(sh, sr, cfg)  # the Python body, op by op
    for k in ("cws", "missed", "unintended", "force_closure"):
        ref = np.array([float(t[k]) for t in looped])
        np.testing.assert_allclose(batched[k], ref, atol=1e-6)
        np.testing.assert_allclose(mapped[k], ref, atol=1e-6)
        np.testing.assert_allclose(eager[k], ref, atol=1e-6)
        assert batched[k].shape == (5,)


def test_contact_pipeline_gradient_is_finite():
    # sigma_r depends on robot contact points; the reduced CWS term must give
    # finite gradients (no NaN from clamps, masks or empty sets).
    rng = np.random.default_rng(2)
    basis = W.sample_basis(jax.random.PRNGKey(0), 128, 0.05)
    p = rng.normal(size=(2, 2, 3, 3)).astype(np.float32) * 0.05
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    mask = np.ones((2, 2, 3), bool)
    mask[1] = False  # the second hand touches nothing
    sh = W.support(basis, *W.primitive_wrenches(p * 1.1, n, mask, 0.1, 8, 0.05))

    def cws(p):
        sr = W.support(basis, *W.primitive_wrenches(p, n, mask, 0.1, 8, 0.05))
        return Cn.contact_terms(sh, sr, Cn.ContactRewardConfig(mode="paper", var=10.0))["cws"]

    g = jax.grad(cws)(jnp.asarray(p))
    assert np.isfinite(g).all() and np.abs(g[0]).max() > 0
    np.testing.assert_array_equal(g[1], 0.0)


def test_contact_position_reward_hand_computed_and_gradient():
    h = np.array([[0.0, 0, 0], [1.0, 0, 0], [9.0, 9, 9]])
    hm = np.array([True, True, False])
    r = np.array([[0.0, 0, 0.1], [5.0, 5, 5]])
    rm = np.array([True, False])
    d_mean = (0.1 + math.sqrt(1.0 + 0.01)) / 2
    assert float(Cn.contact_position_reward(h, hm, r, rm, 0.5)) == pytest.approx(math.exp(-d_mean / 0.5), rel=1e-5)
    # Exact match -> 1; no robot contact -> 0; no contact on either side -> 1.
    assert float(Cn.contact_position_reward(h, hm, h, hm, 0.5)) == pytest.approx(1.0, abs=1e-5)
    assert float(Cn.contact_position_reward(h, hm, r, np.zeros(2, bool), 0.5)) == 0.0
    assert float(Cn.contact_position_reward(h, np.zeros(3, bool), r, np.zeros(2, bool), 0.5)) == 1.0
    assert float(Cn.contact_position_reward(h, np.zeros(3, bool), r, rm, 0.5)) == 0.0
    # Gradient at a coincident contact (distance 0) stays finite.
    g = jax.grad(lambda r: Cn.contact_position_reward(h, hm, r, np.array([True, True]), 0.5))(jnp.asarray(h[:2]))
    assert np.isfinite(g).all()
