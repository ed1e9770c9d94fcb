"""The orthogonal initializer under `jax.vmap`: the same matrices as one init per key, and no CPU deadlock."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np

from wbm.rl.networks import HIDDEN_GAIN, init_mlp


def test_vmapped_init_equals_one_init_per_key():
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    batched = jax.jit(jax.vmap(lambda k: init_mlp(k, (40, 64, 5), 0.01)))(keys)
    for v, key in enumerate(keys):
        layer_keys = jax.random.split(key, 2)
        for i, (gain, shape) in enumerate([(HIDDEN_GAIN, (40, 64)), (0.01, (64, 5))]):
            expected = jax.nn.initializers.orthogonal(scale=gain)(layer_keys[i], shape, jnp.float32)
            np.testing.assert_array_equal(np.asarray(batched[i]["w"][v]), np.asarray(expected))
    w = np.asarray(batched[0]["w"][0])
    np.testing.assert_allclose(w @ w.T, HIDDEN_GAIN**2 * np.eye(40), atol=1e-4)  # (40, 64): orthogonal rows


def test_vmapped_init_of_wide_layers_finishes_on_two_cores():
    """Two variants' 512-wide actor and critic inits in one program: with jaxlib's batched CPU QR this froze
    a 2-core machine for good (all intra-op threads waiting on each other's tasks). Run in a child pinned to
    two cores, so the check holds on bigger machines too."""
    script = textwrap.dedent(
        """
        import jax
        from wbm.rl.networks import init_mlp

        def init(k):
            ka, kc = jax.random.split(k)
            return init_mlp(ka, (551, 512, 256, 128, 56), 0.01), init_mlp(kc, (602, 512, 256, 128, 1), 1.0)

        out = jax.jit(jax.vmap(init))(jax.random.split(jax.random.PRNGKey(0), 2))
        print("done", jax.block_until_ready(out)[0][0]["w"].shape)
        """
    )
    cpus = sorted(os.sched_getaffinity(0))[:2]
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
        env=dict(os.environ, JAX_PLATFORMS="cpu"), preexec_fn=lambda: os.sched_setaffinity(0, cpus),
    )
    assert done.returncode == 0 and "done (2, 551, 512)" in done.stdout, done.stderr[-2000:]


def test_every_orthogonal_init_in_the_package_goes_through_the_vmap_safe_one():
    """A raw `jax.nn.initializers.orthogonal` under a vmap (twin critics, variants) brings the deadlock back."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[2] / "wbm"
    raw = [
        str(p.relative_to(root.parent))
        for p in root.rglob("*.py")
        if "initializers.orthogonal" in p.read_text() and p.name != "networks.py"
    ]
    assert raw == []
