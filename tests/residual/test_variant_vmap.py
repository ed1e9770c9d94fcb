"""Variants side by side (`jax.vmap` over train states whose reward weights are curriculum data) equal separate runs.

A toy env whose reward weight is read from the curriculum, as the Sharpa task
reads its `w/*` entries, keeps the compile cheap; the mechanism under test is
`wbm.residual.train.VariantTrainer`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wbm.residual.train import VariantTrainer, _index, _stack
from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.toy import PointMass


@dataclasses.dataclass(frozen=True)
class WeightedPointMass:
    """`PointMass` whose reach reward is multiplied by `curriculum["w/reach"]`."""

    base: PointMass = PointMass(episode_steps=20)
    action_size: int = 2

    def default_curriculum(self):
        return {"goal_scale": jnp.asarray(1.0, jnp.float32), "w/reach": jnp.asarray(1.0, jnp.float32)}

    def reset(self, key, curriculum=None):
        return self.base.reset(key, self.default_curriculum() if curriculum is None else curriculum)

    def step(self, state, action):
        s = self.base.step(state, action)
        reach = s.metrics["reward/reach"]
        reward = jnp.where(s.terminated, s.reward, s.reward + (state.curriculum["w/reach"] - 1.0) * reach)
        return dataclasses.replace(s, reward=reward)


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: 2 iterations of each trainer (tests/xla_effort.py)
def test_vmapped_variants_equal_separate_runs():
    env = WeightedPointMass()
    config = PPOConfig(
        num_envs=8, num_steps=8, num_epochs=2, num_minibatches=2, num_iterations=10,
        network=NetworkConfig(actor_hidden=(16,), critic_hidden=(16,)),
    )
    weights = (1.0, 0.0)
    seeds = (0, 1)
    curricula = [{"goal_scale": jnp.asarray(1.0), "w/reach": jnp.asarray(w, jnp.float32)} for w in weights]
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    both = VariantTrainer(config, env, None, 2)
    ts = both.init(keys, _stack(curricula))
    for _ in range(2):
        ts, metrics = both.iterate(ts)
    single = VariantTrainer(config, env, None, 1)
    for v in range(2):
        ts1 = single.init(keys[v : v + 1], _stack([curricula[v]]))
        for _ in range(2):
            ts1, m1 = single.iterate(ts1)
        for a, b in zip(jax.tree_util.tree_leaves(_index(ts.params, v)), jax.tree_util.tree_leaves(_index(ts1.params, 0))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)
        np.testing.assert_allclose(float(metrics["reward/step"][v]), float(m1["reward/step"][0]), rtol=1e-4, atol=1e-5)
    # The weight is data: the variant with w = 0 earns no reach reward, the other does.
    assert float(metrics["reward/step"][0]) > float(metrics["reward/step"][1])
    assert not np.allclose(np.asarray(ts.params.log_std[0]), np.asarray(ts.params.log_std[1]))


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: 2 iterations of each trainer (tests/xla_effort.py)
def test_vmapped_flashsac_variants_equal_separate_runs():
    """The same for FlashSAC: the trainer takes either learner's config."""
    from wbm.rl.flashsac_config import FlashSACConfig, FlashSACNetworkConfig

    env = PointMass(episode_steps=20)  # reads its reward weights w/* from the curriculum
    config = FlashSACConfig(
        num_envs=4, num_steps=4, num_iterations=10, updates_per_collection=2, batch_size=8,
        buffer_capacity=4 * 20, learning_starts=4 * 4, precision="fp32",
        network=FlashSACNetworkConfig(actor_width=8, critic_width=8, num_atoms=11),
    )
    base = env.default_curriculum()
    curricula = [dict(base, **{"w/reach": jnp.asarray(w, jnp.float32)}) for w in (1.0, 0.0)]
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (0, 1)])
    both = VariantTrainer(config, env, None, 2)
    ts = both.init(keys, _stack(curricula))
    for _ in range(2):
        ts, metrics = both.iterate(ts)
    assert float(np.asarray(ts.updates)[0]) > 0  # past the warm-up
    single = VariantTrainer(config, env, None, 1)
    for v in range(2):
        ts1 = single.init(keys[v : v + 1], _stack([curricula[v]]))
        for _ in range(2):
            ts1, m1 = single.iterate(ts1)
        for a, b in zip(jax.tree_util.tree_leaves(_index(ts.params, v)), jax.tree_util.tree_leaves(_index(ts1.params, 0))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)
    assert float(metrics["env/reward/reach"][0]) > 0.0 and float(metrics["env/reward/reach"][1]) == 0.0
