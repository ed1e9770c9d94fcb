"""Contact wrench space: friction cones, primitive wrenches, support function.

The contact wrench space (CWS) of a set of frictional point contacts is the
convex hull of their primitive wrenches (CHORD sec. 3.1; see
`shared/facts/reference_numbers.md`, "Contact wrench space"). It is compared
through its support function along a fixed set of unit 6-D directions (the
*basis*), which turns a set of contacts into a fixed-size vector `(B,)` that is
invariant to the order and number of contacts.

Conventions
* Normals point **into** the object (the direction the finger pushes).
* Points and normals are in the object part's COM frame; wrenches are
  `[f ; (p x f) / torque_scale]` with `torque_scale` = the part's bounding
  radius (`wbm.geometry.PartSpec.bounding_radius()`), so that torques are
  commensurate with unit forces.
* Every kernel broadcasts over leading axes and works on numpy inputs.

The public kernels are jitted (static: sizes, flags, `impl`) so that eager
calls — tests, numpy users — run one compiled kernel instead of compiling and
dispatching dozens of small ops; inside another jit they are inlined.

Shapes: `C` contacts, `E` edges per contact (`num_edges`, +1 with the normal),
`M = C * E` wrench columns, `B` basis directions.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

Array = jax.Array

_EPS = 1e-9


def _check_last(name: str, x, size: int) -> None:
    if x.ndim < 1 or x.shape[-1] != size:
        raise ValueError(f"{name} has shape {tuple(x.shape)}, expected (..., {size})")


def tangent_frame(normals) -> tuple[Array, Array]:
    """Two unit tangents `(..., 3), (..., 3)` so that `(t1, t2, n)` is right-handed.

    Branchless construction of Duff et al., "Building an orthonormal basis,
    revisited" (JCGT 2017): smooth in `n` except across the plane n_z = 0, where
    the tangents jump by a rotation about `n` (the cone as a set barely moves).
    `normals` must be unit length.
    """
    n = jnp.asarray(normals)
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    sign = jnp.where(nz >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t1 = jnp.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx], axis=-1)
    t2 = jnp.stack([b, sign + ny * ny * a, -ny], axis=-1)
    return t1, t2


@functools.partial(jax.jit, static_argnames=("num_edges", "include_normal",))
def friction_cone(normals, mu: float, num_edges: int, include_normal: bool = True) -> Array:
    """Unit edge forces of the polyhedral Coulomb cone around each inward normal.

    Edge e is `normalize(n + mu (cos t_e t1 + sin t_e t2))` with
    `t_e = 2 pi e / num_edges` (facts: d = 8 edges, mu = 0.1, the normal itself
    appended in the public release).

    Args:
      normals: `(..., 3)` inward contact normals (normalized here).
      mu: friction coefficient of the cone.
      num_edges: number of edges of the polygonal cone.
      include_normal: append the normal as one more column.

    Returns:
      `(..., E, 3)` unit forces, `E = num_edges + include_normal`; the normal,
      when included, is the last column.
    """
    n = jnp.asarray(normals)
    _check_last("normals", n, 3)
    if num_edges < 1:
        raise ValueError(f"num_edges={num_edges}, expected >= 1")
    n = n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), _EPS)
    t1, t2 = tangent_frame(n)
    theta = 2.0 * math.pi * jnp.arange(num_edges, dtype=n.dtype) / num_edges  # (E0,)
    cos, sin = jnp.cos(theta)[:, None], jnp.sin(theta)[:, None]  # (E0, 1)
    edges = n[..., None, :] + mu * (cos * t1[..., None, :] + sin * t2[..., None, :])  # (..., E0, 3)
    # All edges have the same norm sqrt(1 + mu^2): divide once, no per-edge norm.
    edges = edges / jnp.sqrt(1.0 + jnp.square(mu))
    if include_normal:
        edges = jnp.concatenate([edges, n[..., None, :]], axis=-2)  # (..., E0 + 1, 3)
    return edges


@functools.partial(jax.jit, static_argnames=("num_edges", "include_normal",))
def primitive_wrenches(
    points,
    normals,
    mask,
    mu: float,
    num_edges: int,
    torque_scale,
    include_normal: bool = True,
) -> tuple[Array, Array]:
    """Primitive wrench columns of a set of point contacts on one rigid part.

    Args:
      points: `(..., C, 3)` contact points in the part's COM frame (m).
      normals: `(..., C, 3)` inward normals in the same frame.
      mask: `(..., C)` bool, True for a real contact. Invalid contacts may hold
        any value (even NaN): they are replaced before any arithmetic, so they
        affect neither values nor gradients.
      mu, num_edges, include_normal: the friction cone (see `friction_cone`).
      torque_scale: scalar or `(...)` torque normalizer `rc` (m), the part's
        bounding radius.

    Returns:
      wrenches: `(..., C*E, 6)` columns `[f ; (p x f) / rc]`, contact-major
        (column `c * E + e` is edge e of contact c); zero for invalid contacts.
      wrench_mask: `(..., C*E)` bool.
    """
    p = jnp.asarray(points)
    n = jnp.asarray(normals)
    m = jnp.asarray(mask).astype(bool)
    _check_last("points", p, 3)
    _check_last("normals", n, 3)
    if p.shape[-2:] != n.shape[-2:] or m.shape[-1:] != p.shape[-2:-1]:
        raise ValueError(
            f"points {tuple(p.shape)}, normals {tuple(n.shape)} and mask {tuple(m.shape)} disagree: "
            "expected (..., C, 3), (..., C, 3) and (..., C)"
        )
    # Sanitize invalid contacts so garbage cannot leak into values or gradients.
    p = jnp.where(m[..., None], p, 0.0)
    n = jnp.where(m[..., None], n, jnp.array([0.0, 0.0, 1.0], dtype=n.dtype))
    f = friction_cone(n, mu, num_edges, include_normal)  # (..., C, E, 3)
    rc = jnp.asarray(torque_scale, dtype=f.dtype)[..., None, None, None]
    tau = jnp.cross(p[..., None, :], f) / rc  # (..., C, E, 3)
    w = jnp.concatenate([f, tau], axis=-1)  # (..., C, E, 6)
    w = jnp.where(m[..., None, None], w, 0.0)
    num_cols = w.shape[-3] * w.shape[-2]
    w = w.reshape(*w.shape[:-3], num_cols, 6)  # (..., M, 6)
    wm = jnp.broadcast_to(m[..., None], (*m.shape, f.shape[-2])).reshape(*m.shape[:-1], num_cols)  # (..., M)
    return w, wm


@functools.partial(jax.jit, static_argnames=("num_directions",))
def sample_basis(key, num_directions: int, torque_scale) -> Array:
    """Unit 6-D directions for the support function, shared by human and robot.

    Standard normal samples, the torque half divided by `torque_scale`, then
    normalized; b = 512 per part. The public release's sampler has this
    argument but every caller passes 1.0 (plain normalized standard normal,
    mean force share of |b|^2 about 0.5): pass 1.0 to build the release's
    basis, and let the part's rc enter through the wrench columns only
    (`primitive_wrenches(..., torque_scale=rc)`). A torque_scale of rc here as
    well makes the directions mostly torque (facts: "Contact wrench space").

    Args:
      key: a `jax.random` key.
      num_directions: B.
      torque_scale: scalar or `(...)` per-part scale; `(...)` gives one basis
        per part.

    Returns:
      `(..., B, 6)` unit directions.
    """
    rc = jnp.asarray(torque_scale, dtype=jnp.float32)
    g = jax.random.normal(key, (*rc.shape, num_directions, 6), dtype=jnp.float32)  # (..., B, 6)
    scale = jnp.concatenate([jnp.ones((*rc.shape, 1, 3)), jnp.broadcast_to(1.0 / rc[..., None, None], (*rc.shape, 1, 3))], -1)
    g = g * scale
    return g / jnp.linalg.norm(g, axis=-1, keepdims=True)


_MAX_CHUNK = 24


def _unrolled_max(basis: Array, wrenches: Array, mask: Array, max_chunk: int, with_argmax: bool):
    # XLA's CPU backend does not fuse a reduce with its producers, and a dot is
    # never fused: `max(basis @ w^T)` would materialize the (..., B, M) products
    # (4.8 GB for 4096 envs x 2 hands x 2 parts x 512 x 144). Instead the max
    # over a chunk of columns is written out as a chain of elementwise
    # maximums, which XLA fuses into one loop kernel whose only output is the
    # (..., B) running max; a fori_loop walks the chunks. Temporary memory is
    # the accumulator plus one chunk slice, independent of M.
    m_total = wrenches.shape[-2]
    num_chunks = max(1, -(-m_total // max_chunk))
    chunk = -(-m_total // num_chunks)  # balanced chunks: little padding
    pad = num_chunks * chunk - m_total
    if pad:
        wrenches = jnp.concatenate([wrenches, jnp.zeros((*wrenches.shape[:-2], pad, 6), wrenches.dtype)], -2)
        mask = jnp.concatenate([mask, jnp.zeros((*mask.shape[:-1], pad), bool)], -1)
    out_shape = jnp.broadcast_shapes(basis.shape[:-1], (*wrenches.shape[:-2], basis.shape[-2]))

    def chunk_max(j, carry):
        acc, idx = carry
        w = jax.lax.dynamic_slice_in_dim(wrenches, j * chunk, chunk, axis=-2)  # (..., chunk, 6)
        mk = jax.lax.dynamic_slice_in_dim(mask, j * chunk, chunk, axis=-1)  # (..., chunk)
        for m in range(chunk):
            wm = w[..., m, :]  # (..., 6)
            d = basis[..., 0] * wm[..., 0, None]
            for k in range(1, 6):
                d = d + basis[..., k] * wm[..., k, None]  # (..., B)
            # Masked columns read 0, which is also the clamp at 0.
            d = jnp.where(mk[..., m, None], d, 0.0)
            if with_argmax:
                idx = jnp.where(d > acc, j * chunk + m, idx)
            acc = jnp.maximum(acc, d)
        return acc, idx

    carry = (jnp.zeros(out_shape, basis.dtype), jnp.full(out_shape, -1, jnp.int32) if with_argmax else None)
    if num_chunks == 1:
        return chunk_max(0, carry)
    return jax.lax.fori_loop(0, num_chunks, chunk_max, carry)


def _sum_to_shape(x: Array, shape: tuple[int, ...]) -> Array:
    """Sum a broadcast cotangent back to an input's shape."""
    lead = x.ndim - len(shape)
    x = jnp.sum(x, axis=tuple(range(lead))) if lead else x
    axes = tuple(i for i, (a, b) in enumerate(zip(x.shape, shape)) if b == 1 and a != 1)
    return jnp.sum(x, axis=axes, keepdims=True) if axes else x


@functools.partial(jax.custom_vjp, nondiff_argnums=(3,))
def _support_unrolled(basis: Array, wrenches: Array, mask: Array, max_chunk: int) -> Array:
    return _unrolled_max(basis, wrenches, mask, max_chunk, with_argmax=False)[0]


def _support_unrolled_fwd(basis, wrenches, mask, max_chunk):
    sigma, idx = _unrolled_max(basis, wrenches, mask, max_chunk, with_argmax=True)
    return sigma, (basis, wrenches, mask, idx)


def _support_unrolled_bwd(max_chunk, res, g):
    # The max picks one column per direction: d sigma_b = basis_b . d w_idx(b)
    # (+ w_idx(b) . d basis_b), zero where sigma_b was clamped (idx = -1). A
    # gather and a scatter-add: linear in B and M, and far cheaper to compile
    # than differentiating the unrolled chain (ties go to the first column).
    basis, wrenches, mask, idx = res
    lead = idx.shape[:-1]
    w_b = jnp.broadcast_to(wrenches, (*lead, *wrenches.shape[-2:]))  # (..., M, 6)
    hit = idx >= 0
    safe = jnp.where(hit, idx, 0)
    g = jnp.where(hit, g, 0.0)
    chosen = jnp.take_along_axis(w_b, safe[..., None], axis=-2)  # (..., B, 6)
    g_basis = _sum_to_shape(g[..., None] * chosen, basis.shape)
    contrib = g[..., None] * jnp.broadcast_to(basis, (*idx.shape, 6))  # (..., B, 6)
    flat_c = contrib.reshape(-1, idx.shape[-1], 6)
    flat_i = safe.reshape(-1, idx.shape[-1])
    m_cols = wrenches.shape[-2]
    g_w = jax.vmap(lambda i, c: jnp.zeros((m_cols, 6), c.dtype).at[i].add(c))(flat_i, flat_c)
    g_w = _sum_to_shape(g_w.reshape(*lead, m_cols, 6), wrenches.shape)
    return g_basis, g_w, None


_support_unrolled.defvjp(_support_unrolled_fwd, _support_unrolled_bwd)


def _support_reduce(basis: Array, wrenches: Array, mask: Array) -> Array:
    # Broadcast products then one reduce: XLA:GPU may fuse this into a single
    # reduction kernel; XLA:CPU materializes the (..., B, M) products.
    b = basis[..., :, None, :]  # (..., B, 1, 6)
    w = wrenches[..., None, :, :]  # (..., 1, M, 6)
    dots = b[..., 0] * w[..., 0]
    for d in range(1, 6):
        dots = dots + b[..., d] * w[..., d]  # (..., B, M)
    return jnp.max(jnp.where(mask[..., None, :], dots, 0.0), axis=-1)


def _support_matmul(basis: Array, wrenches: Array, mask: Array) -> Array:
    dots = jnp.einsum("...bd,...md->...bm", basis, wrenches, precision="highest")  # (..., B, M), materialized
    return jnp.max(jnp.where(mask[..., None, :], dots, 0.0), axis=-1)


@functools.partial(jax.jit, static_argnames=("impl", "max_chunk"))
def support(basis, wrenches, mask, *, impl: str = "unrolled", max_chunk: int = _MAX_CHUNK) -> Array:
    """Support function of the wrench hull along each basis direction.

    `sigma_b = max(0, max over valid columns m of basis_b . w_m)`; all zeros
    when no column is valid. The clamp makes "no contact" and "contact that
    cannot push along b" read the same, as in the paper.

    Args:
      basis: `(B, 6)` or `(..., B, 6)` unit directions (leading axes broadcast
        against the wrenches', e.g. one basis per part `(K, B, 6)`).
      wrenches: `(..., M, 6)` wrench columns.
      mask: `(..., M)` bool, True for a valid column.
      impl: how the max is computed (same values, different memory/speed):
        "unrolled" (default) — chunks of <= `max_chunk` columns, each a fused
        chain of elementwise maximums; temporary memory O(... * B), no
        `(..., B, M)` array on any backend.
        "reduce" — broadcast products and one max-reduce (XLA:CPU
        materializes the products; XLA:GPU may fuse them into the reduction —
        see benchmarks/rewards.py).
        "matmul" — einsum then max; always materializes `(..., B, M)`; a
        reference for benchmarks.
      max_chunk: columns per fused chunk for impl="unrolled" (compile time
        grows with it; M is split into balanced chunks).

    Returns:
      `(..., B)` support values >= 0.
    """
    basis = jnp.asarray(basis)
    wrenches = jnp.asarray(wrenches)
    mask = jnp.asarray(mask).astype(bool)
    _check_last("basis", basis, 6)
    _check_last("wrenches", wrenches, 6)
    if basis.ndim < 2 or wrenches.ndim < 2:
        raise ValueError(f"basis {tuple(basis.shape)} and wrenches {tuple(wrenches.shape)}: expected (B, 6) and (..., M, 6)")
    if mask.shape != wrenches.shape[:-1]:
        raise ValueError(f"mask has shape {tuple(mask.shape)}, expected wrenches.shape[:-1] = {tuple(wrenches.shape[:-1])}")
    dtype = jnp.result_type(basis.dtype, wrenches.dtype, jnp.float32)
    basis, wrenches = basis.astype(dtype), wrenches.astype(dtype)
    if impl == "unrolled":
        return _support_unrolled(basis, wrenches, mask, max_chunk)
    if impl == "reduce":
        return _support_reduce(basis, wrenches, mask)
    if impl == "matmul":
        return _support_matmul(basis, wrenches, mask)
    raise ValueError(f"support: impl={impl!r}, expected 'unrolled', 'reduce' or 'matmul'")


@functools.partial(jax.jit, static_argnames=("refine_steps", "num_starts",))
def ferrari_canny_epsilon(basis, wrenches, mask, *, refine_steps: int = 0, num_starts: int = 64) -> Array:
    """Ferrari–Canny epsilon: radius of the largest origin-centred ball in the wrench hull.

    The exact value is the minimum of the support function over the unit
    sphere; > 0 certifies force closure. With `refine_steps=0` this is the
    minimum over the basis directions (the issue's definition), an upper bound
    that converges slowly as B grows: the support function rises linearly away
    from the minimizing facet normal, so in 6-D random directions rarely land
    close enough: on random 3–16 contact grasps the error is still 7–43 % at
    B = 1,000,000 (see tests/rewards/test_ferrari_canny.py).

    With `refine_steps > 0`, the `num_starts` best basis directions are
    polished by normalized gradient steps on the sphere of a log-sum-exp
    smoothed support whose temperature is annealed from 0.02 to 1e-5 (step
    angle from 0.05 to 2e-4 rad). The value reported is still the exact
    support at unit directions, so it never drops below the true epsilon; with
    300 steps and 64 starts it lands within 1 % of the convex-hull value
    (measured on 18 random force-closure grasps: worst 0.22 % from a 4096
    basis, 0.93 % from 512). Where the grasp is not in force closure it finds
    a zero-support direction even when no basis direction had one.

    Args:
      basis: `(B, 6)` or `(..., B, 6)` unit directions.
      wrenches: `(..., M, 6)`; mask: `(..., M)`.
      refine_steps: gradient steps per start (0 = no refinement).
      num_starts: starts taken from the basis (clipped to B).

    Returns:
      `(...)` epsilon >= 0 (0 when not in force closure along some direction).
    """
    sigma = support(basis, wrenches, mask)  # (..., B)
    eps = jnp.min(sigma, axis=-1)
    if refine_steps <= 0:
        return eps
    basis = jnp.asarray(basis, sigma.dtype)
    wrenches = jnp.asarray(wrenches, sigma.dtype)
    mask = jnp.asarray(mask).astype(bool)
    s = min(num_starts, basis.shape[-2])
    _, idx = jax.lax.top_k(-sigma, s)  # (..., S) the lowest supports
    basis_b = jnp.broadcast_to(basis, (*sigma.shape, 6))
    u0 = jnp.take_along_axis(basis_b, idx[..., None], axis=-2)  # (..., S, 6)
    u_final = _refine_directions(u0, wrenches, mask, refine_steps)
    eps_ref = jnp.min(support(u_final, wrenches, mask), axis=-1)
    return jnp.minimum(eps, eps_ref)


def _refine_directions(u, wrenches, mask, steps: int, tau=(0.02, 1e-5), step=(0.05, 2e-4)):
    """Descend the smoothed support on the sphere; `u (..., S, 6)` -> `(..., S, 6)`."""

    def body(i, u):
        frac = i / steps
        t = tau[0] * (tau[1] / tau[0]) ** frac
        lr = step[0] * (step[1] / step[0]) ** frac
        dots = jnp.einsum("...sd,...md->...sm", u, wrenches)  # (..., S, M), small
        # -1e9 keeps masked columns out without producing NaN for an empty set.
        logits = jnp.where(mask[..., None, :], dots, -1e9) / t
        p = jax.nn.softmax(logits, axis=-1)
        g = jnp.einsum("...sm,...md->...sd", p, wrenches)  # gradient of t*LSE w.r.t. u
        g = g - jnp.sum(g * u, axis=-1, keepdims=True) * u  # tangent to the sphere
        g = g / jnp.maximum(jnp.linalg.norm(g, axis=-1, keepdims=True), 1e-12)
        u = u - lr * g
        return u / jnp.linalg.norm(u, axis=-1, keepdims=True)

    return jax.lax.fori_loop(0, steps, body, u)
