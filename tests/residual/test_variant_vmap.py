"""Variants side by side (`jax.vmap` over train states whose reward weights are curriculum data) equal separate runs.

A toy env whose reward weight is read from the curriculum, as the Sharpa task
reads its `w/*` entries, keeps the compile cheap; the mechanism under test is
`wbm.residual.train.VariantTrainer`, and what a second run in the same process (a resume) reuses of it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wbm.residual.train import VariantTrainer, _index, _stack, _unbatched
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


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: one small iteration (tests/xla_effort.py)
def test_a_trainer_traces_and_compiles_its_programs_once():
    """A second `train_variants` call on the same trainer (a resume in one process) traces and compiles nothing
    again: a retrace of the same program after others may lower to another module and miss the persistent cache
    (`VariantTrainer.__init__`). The resume's checkpoint template is the batched abstract state without its
    variant axis, i.e. what `jax.eval_shape` of one variant's init gives."""
    from wbm.rl.learner import init_train_state

    env = WeightedPointMass()
    config = PPOConfig(
        num_envs=4, num_steps=4, num_epochs=1, num_minibatches=1, num_iterations=10,
        network=NetworkConfig(actor_hidden=(8,), critic_hidden=(8,)),
    )
    curricula = _stack([env.default_curriculum()] * 2)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (0, 1)])
    trainer = VariantTrainer(config, env, None, 2)
    shapes = trainer.state_shapes(keys, curricula)
    assert trainer.state_shapes(keys, curricula) is shapes
    trainer.lower_iterate(shapes)()
    compiled = trainer._iterate_aot
    trainer.lower_iterate(trainer.state_shapes(keys, curricula))()  # lowers and compiles nothing
    assert trainer._iterate_aot is compiled
    ts, metrics = trainer.iterate(trainer.init(keys, curricula))
    assert np.asarray(metrics["reward/step"]).shape == (2,)
    one = jax.eval_shape(lambda k: init_train_state(config, env, k), keys[0])
    template = _unbatched(shapes)
    assert jax.tree_util.tree_structure(template) == jax.tree_util.tree_structure(one)
    for a, b in zip(jax.tree_util.tree_leaves(template), jax.tree_util.tree_leaves(one)):
        assert (a.shape, a.dtype) == (b.shape, b.dtype)
    assert all(x.shape[0] == 2 for x in jax.tree_util.tree_leaves(shapes))


def test_a_task_env_is_built_again_only_when_its_config_or_input_files_change(tmp_path, monkeypatch):
    """`task_env` (what `train_variants` builds when given no env): an equal config whose files are unchanged
    gives the same env object (so `variant_trainer` finds its compiled programs); another config, or a changed
    demo, its retargeted hands beside it, plan or file of the tracker folder, builds a new one; another demo's file
    in the same folder does not."""
    import os

    import wbm.residual.train as train
    from wbm.residual.g1_config import g1_residual_config

    demo = tmp_path / "box.npz"
    hands = tmp_path / "box.dex3_ref.npz"
    plan = tmp_path / "plan.npz"
    tracker = tmp_path / "tracker"
    (tracker / "iter_1").mkdir(parents=True)
    weights = tracker / "iter_1" / "params.safetensors"
    other = tmp_path / "boxes.npz"  # another demo: not one of box.npz's files
    for f in (demo, hands, plan, weights, other):
        f.write_bytes(b"x")
    built = []
    monkeypatch.setattr(train, "build_task", lambda task: built.append(task) or object())
    cfg = lambda reward="cws": g1_residual_config(str(demo), str(plan), reward, tracker=str(tracker))  # noqa: E731
    train._stamped_task_env.cache_clear()
    try:
        first = train.task_env(cfg())
        assert train.task_env(cfg()) is first and len(built) == 1
        other.write_bytes(b"xy")
        assert train.task_env(cfg()) is first and len(built) == 1
        for i, f in enumerate((hands, demo, weights)):
            f.write_bytes(b"x" * (3 + i))  # another size: a new stamp whatever the clock's resolution
            assert train.task_env(cfg()) is not first and len(built) == 2 + i
            first = train.task_env(cfg())
        os.utime(plan, ns=(1, 1))
        assert train.task_env(cfg()) is not first and len(built) == 5
        assert train.task_env(cfg("none")) is not train.task_env(cfg()) and len(built) == 6
    finally:
        train._stamped_task_env.cache_clear()  # no stand-in env left for a later test
