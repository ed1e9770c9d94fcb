"""Contact readout per hand and object part: the input of `wbm.rewards.wrench.primitive_wrenches`.

Output (unbatched; `H` hands, `K` object parts, `C = L * P` contacts kept per
(hand, part), `L` contact links per hand, `P` contacts kept per link):

* `points_p (H, K, C, 3)`: contact points in the part's frame (m);
* `normals_p (H, K, C, 3)`: unit normals **into the object** in the part's frame;
* `mask (H, K, C)`: True for a real contact;
* `dist (H, K, C)`: signed distance (negative = penetration);
* `force (H, K, C)`: normal contact force (N), where the backend gives it.

Choices:

* **C.** Slot `c = l * P + p` holds the `p`-th deepest contact between link
  `l` of the hand (the robot's contact-link list, e.g.
  `robots.g1_dex3.constants.HAND_CONTACT_LINKS`) and the part. `P = 1`
  (default) keeps the deepest contact of every link: each phalanx and the palm
  contribute at most one frictional point contact, so `C = L` (7 for a Dex3
  hand, 22 for a Sharpa hand) and the wrench columns per hand and part are
  `L * (d + 1)`. A palm pressed flat on a box face loses its other corner
  contacts at `P = 1`; raise `P` where that matters.
* **Point.** MuJoCo's contact position: the midpoint between the two surfaces
  (within half the penetration, ~1 mm, of either surface).
* **Part frame.** The part body's frame (`xpos`, `xquat`), which
  `wbm.sim.scene` puts at the part's centre of mass with the primitive's
  canonical axes (`wbm.geometry.spec`): the frame demo contacts are stored in.
* **In contact.** `dist < dist_threshold` (default 0: touching or
  penetrating), for candidates between a hand link's geoms and the part's geoms.
* **Timing.** Contacts of a step are those MuJoCo computed at the start of its
  last substep (MuJoCo C and MJX alike: `mj_step` collides, then integrates).

Backends:

* MJX `impl="jax"` lays out its contact buffer statically: every candidate
  geom pair owns fixed slots (`collision_driver`: function groups in order,
  each pair repeated `ncon` times, then sorted by condim). `build_contact_layout`
  replays that layout with numpy once, so the readout is a gather of a few
  hundred slots followed by a top-P over at most a handful per link.
  `max_geom_pairs` / `max_contact_points` (model numerics) make the layout
  dynamic; such models use the generic path.
* MuJoCo C (`mujoco.MjData.contact`) and MJX `impl="warp"` (one contact
  buffer shared by all worlds, with a world id per contact) go through the
  generic path: every contact is mapped to its (world, hand, part, link) segment
  with lookup tables and the deepest contacts per segment are found with
  segment reductions, O(number of contacts).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wbm.math import quat_rotate, quat_rotate_inv
from wbm.sim.scene import part_body_name

Array = jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ContactReadout:
    """Contacts per hand and part (shapes in the module docstring; batched envs add `(N,)`)."""

    points_p: Array  # (H, K, C, 3)
    normals_p: Array  # (H, K, C, 3)
    mask: Array  # (H, K, C) bool
    dist: Array  # (H, K, C)
    force: Array  # (H, K, C)


@dataclasses.dataclass(frozen=True, eq=False)
class ContactLayout:
    """Static description of the readout (numpy; built once per model).

    Attributes:
      hand_links: `(H, L)` link (body) names per hand.
      part_bodies: `(K,)` part body names.
      per_link: P.
      dist_threshold: contact when `dist < dist_threshold` (m).
      part_body_id: `(K,)` body ids of the parts.
      geom_link: `(ngeom,)` `h * L + l` for geoms on link l of hand h, else -1.
      geom_part: `(ngeom,)` k for geoms on part k, else -1.
      cone: the model's friction cone (`mujoco.mjtCone` value), for forces.
      slots: `(H, K, L, S)` MJX-JAX contact buffer slots of each (hand, part, link),
        -1 padded; None when the model's MJX layout is dynamic.
      slot_sign: `(H, K, L, S)` +1 where the slot's normal already points from
        the robot into the object (robot geom first), -1 where it must flip.
      ncon: size of the MJX-JAX contact buffer (-1 when `slots` is None).
    """

    hand_links: tuple[tuple[str, ...], ...]
    part_bodies: tuple[str, ...]
    per_link: int
    dist_threshold: float
    part_body_id: np.ndarray
    geom_link: np.ndarray
    geom_part: np.ndarray
    cone: int
    slots: np.ndarray | None
    slot_sign: np.ndarray | None
    ncon: int

    @property
    def num_hands(self) -> int:
        return len(self.hand_links)

    @property
    def num_parts(self) -> int:
        return len(self.part_bodies)

    @property
    def num_links(self) -> int:
        return len(self.hand_links[0])

    @property
    def num_contacts(self) -> int:
        """C, contacts kept per (hand, part)."""
        return self.num_links * self.per_link

    @property
    def shape(self) -> tuple[int, int, int]:
        """(H, K, C)."""
        return self.num_hands, self.num_parts, self.num_contacts


# ---------------------------------------------------------------------------
# MJX-JAX contact buffer layout
# ---------------------------------------------------------------------------


def mjx_contact_geoms(model: mujoco.MjModel) -> np.ndarray | None:
    """`(ncon, 2)` geom ids of every slot of MJX-JAX's contact buffer, in buffer order.

    Replays `mujoco.mjx._src.collision_driver.collision` (mujoco-mjx 3.17): the
    candidate pairs grouped by collision function (insertion order of
    `_geom_groups`), each pair repeated `ncon` times for its function, then the
    groups concatenated by increasing condim. Returns None when the layout is
    dynamic (`max_geom_pairs` or `max_contact_points` set). A test checks the
    result against the buffer MJX fills.
    """
    from mujoco.mjx._src import collision_driver as cd  # private, pinned with mujoco-mjx

    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT:
        return np.zeros((0, 2), dtype=np.int32)
    if cd._numeric(model, "max_geom_pairs") > -1 or cd._numeric(model, "max_contact_points") > -1:
        return None
    by_condim: dict[int, list[np.ndarray]] = {}
    for key, pairs in cd._geom_groups(model).items():
        func = cd._COLLISION_FUNC.get(key.types)
        if func is None:
            t1, t2 = (mujoco.mjtGeom(int(t)).name for t in key.types)
            raise ValueError(f"MJX (impl='jax') has no collision function for {t1} vs {t2}; use other primitives")
        geom = np.asarray(pairs, dtype=np.int32)[:, :2]
        by_condim.setdefault(int(key.condim), []).append(np.repeat(geom, func.ncon, axis=0))
    chunks = [g for c in sorted(by_condim) for g in by_condim[c]]
    out = np.concatenate(chunks, axis=0) if chunks else np.zeros((0, 2), dtype=np.int32)
    expected = cd.make_condim(model).size
    if out.shape[0] != expected:
        raise RuntimeError(
            f"replayed MJX contact layout has {out.shape[0]} slots but MJX allocates {expected}; "
            "the mujoco-mjx version changed its collision driver"
        )
    return out


def _body_id(model: mujoco.MjModel, name: str, what: str) -> int:
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if bid < 0:
        raise KeyError(f"contact layout: {what} body {name!r} is not in the model")
    return bid


def build_contact_layout(
    model: mujoco.MjModel,
    hand_links: Sequence[Sequence[str]],
    part_bodies: Sequence[str],
    per_link: int = 1,
    dist_threshold: float = 0.0,
) -> ContactLayout:
    """The readout's static tables for a compiled model.

    Args:
      model: the compiled scene (the same one MJX runs).
      hand_links: per hand, the names of the bodies whose geoms count as that
        hand's contacts, in readout order (all hands the same length L).
      part_bodies: the object part bodies, in demo part order (K).
      per_link: P, contacts kept per link and part.
      dist_threshold: a candidate counts as a contact when `dist <` this (m).
    """
    hand_links = tuple(tuple(h) for h in hand_links)
    part_bodies = tuple(part_bodies)
    if not hand_links or not part_bodies:
        raise ValueError("contact layout: expected at least one hand and one part")
    num_links = len(hand_links[0])
    if any(len(h) != num_links for h in hand_links):
        raise ValueError(f"contact layout: hands have {[len(h) for h in hand_links]} links; expected the same count")
    if per_link < 1:
        raise ValueError(f"contact layout: per_link={per_link}, expected >= 1")
    geom_body = np.asarray(model.geom_bodyid)
    collides = (np.asarray(model.geom_contype) | np.asarray(model.geom_conaffinity)) != 0
    geom_link = np.full(model.ngeom, -1, dtype=np.int32)
    for h, links in enumerate(hand_links):
        for l, name in enumerate(links):
            bid = _body_id(model, name, f"hand {h} link")
            hit = (geom_body == bid) & collides
            if np.any(geom_link[hit] >= 0):
                raise ValueError(f"contact layout: link {name!r} is listed for more than one hand or link")
            geom_link[hit] = h * num_links + l
    geom_part = np.full(model.ngeom, -1, dtype=np.int32)
    part_ids = np.array([_body_id(model, name, "part") for name in part_bodies], dtype=np.int32)
    for k, bid in enumerate(part_ids):
        hit = (geom_body == bid) & collides
        if not np.any(hit):
            raise ValueError(f"contact layout: part body {part_bodies[k]!r} has no collision geom")
        geom_part[hit] = k

    slots = slot_sign = None
    ncon = -1
    geoms = mjx_contact_geoms(model)
    if geoms is not None:
        ncon = geoms.shape[0]
        H, K, L = len(hand_links), len(part_bodies), num_links
        lists: dict[tuple[int, int, int], list[tuple[int, float]]] = {}
        for s, (g1, g2) in enumerate(geoms):
            for robot, obj, sign in ((g1, g2, 1.0), (g2, g1, -1.0)):
                if geom_link[robot] >= 0 and geom_part[obj] >= 0:
                    h, l = divmod(int(geom_link[robot]), L)
                    lists.setdefault((h, int(geom_part[obj]), l), []).append((s, sign))
        width = max((len(v) for v in lists.values()), default=1)
        slots = np.full((H, K, L, width), -1, dtype=np.int32)
        slot_sign = np.ones((H, K, L, width), dtype=np.float32)
        for (h, k, l), entries in lists.items():
            for i, (s, sign) in enumerate(entries):
                slots[h, k, l, i] = s
                slot_sign[h, k, l, i] = sign
    return ContactLayout(
        hand_links=hand_links,
        part_bodies=part_bodies,
        per_link=int(per_link),
        dist_threshold=float(dist_threshold),
        part_body_id=part_ids,
        geom_link=geom_link,
        geom_part=geom_part,
        cone=int(model.opt.cone),
        slots=slots,
        slot_sign=slot_sign,
        ncon=ncon,
    )


# ---------------------------------------------------------------------------
# Shared tail: part frame and packing
# ---------------------------------------------------------------------------


def _to_part_frame(pos_w, normal_w, part_pos_w, part_quat_w):
    """World points/normals `(..., K, C, 3)` -> part frames given `(..., K, 3)`, `(..., K, 4)`."""
    q = part_quat_w[..., :, None, :]
    return quat_rotate_inv(q, pos_w - part_pos_w[..., :, None, :]), quat_rotate_inv(q, normal_w)


def contacts_to_world(readout: ContactReadout, part_pos_w, part_quat_w) -> tuple[Array, Array]:
    """Points and normals of a readout back in the world frame (e.g. for `rollout.npz`).

    Args:
      readout: `(..., H, K, C, ...)` contacts in part frames.
      part_pos_w, part_quat_w: `(..., K, 3)`, `(..., K, 4)` the part frames they were read in.

    Returns:
      points_w, normals_w `(..., H, K, C, 3)`, zero where the mask is False.
    """
    pos = jnp.asarray(part_pos_w)[..., None, :, None, :]  # (..., 1, K, 1, 3)
    quat = jnp.asarray(part_quat_w)[..., None, :, None, :]
    m = readout.mask[..., None]
    points_w = jnp.where(m, pos + quat_rotate(quat, readout.points_p), 0.0)
    normals_w = jnp.where(m, quat_rotate(quat, readout.normals_p), 0.0)
    return points_w, normals_w


def _normal_force_per_slot(efc_force, efc_address: np.ndarray, dim: np.ndarray, cone: int) -> Array:
    """`(ncon,)` normal force of every MJX-JAX slot (static addresses)."""
    ncon = efc_address.shape[0]
    if ncon == 0:
        return jnp.zeros((0,), dtype=efc_force.dtype)
    pyramidal = cone == int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
    rows = np.where((dim > 1) & pyramidal, 2 * (dim - 1), 1)  # pyramid: the normal force is the sum of edge forces
    width = int(rows.max())
    idx = efc_address[:, None] + np.arange(width)[None, :]
    use = (np.arange(width)[None, :] < rows[:, None]) & (efc_address[:, None] >= 0)
    idx = np.where(use, idx, 0)
    return jnp.sum(jnp.where(use, efc_force[idx], 0.0), axis=-1)


# ---------------------------------------------------------------------------
# MJX-JAX: static gather
# ---------------------------------------------------------------------------


def read_contacts_mjx(layout: ContactLayout, data) -> ContactReadout:
    """Readout of one env from MJX data (any impl; the static gather for impl="jax").

    Args:
      layout: from `build_contact_layout` on the model MJX runs.
      data: unbatched `mjx.Data` (vmap this function for a batch).
    """
    impl = getattr(data, "impl", None)
    impl_name = getattr(impl, "value", str(impl)).lower()
    if impl_name == "warp":
        return read_contacts_warp(layout, data)
    if layout.slots is None:
        c = data._impl.contact
        readout = read_contacts_generic(
            layout,
            geom=c.geom,
            dist=c.dist,
            pos_w=c.pos,
            normal_w=c.frame[:, 0],
            force=_normal_force_per_slot(data._impl.efc_force, np.asarray(c.efc_address), np.asarray(c.dim), layout.cone),
            active=jnp.ones(c.dist.shape, bool),
            part_pos_w=data.xpos[layout.part_body_id][None],
            part_quat_w=data.xquat[layout.part_body_id][None],
        )
        return jax.tree_util.tree_map(lambda x: x[0], readout)
    c = data._impl.contact
    if c.dist.shape[0] != layout.ncon:
        raise ValueError(
            f"contact layout expects an MJX contact buffer of {layout.ncon} slots, the data has "
            f"{c.dist.shape[0]}: build the layout from the model this data belongs to"
        )
    slots = layout.slots  # (H, K, L, S)
    exists = slots >= 0
    safe = np.where(exists, slots, 0)
    dist = jnp.where(exists, c.dist[safe], jnp.inf)  # (H, K, L, S)
    force_all = _normal_force_per_slot(data._impl.efc_force, np.asarray(c.efc_address), np.asarray(c.dim), layout.cone)
    return _select_per_link(
        layout,
        dist=dist,
        pos_w=c.pos[safe],
        normal_w=c.frame[safe, 0] * layout.slot_sign[..., None],
        force=force_all[safe],
        part_pos_w=data.xpos[layout.part_body_id],
        part_quat_w=data.xquat[layout.part_body_id],
    )


def _select_per_link(layout: ContactLayout, dist, pos_w, normal_w, force, part_pos_w, part_quat_w) -> ContactReadout:
    """Deepest P of S candidates per (hand, part, link): `(H, K, L, S, ...)` -> readout."""
    H, K, L = layout.num_hands, layout.num_parts, layout.num_links
    P = layout.per_link
    S = dist.shape[-1]
    valid = dist < layout.dist_threshold  # inf (no slot) is never valid
    key = jnp.where(valid, dist, jnp.inf)
    if S > P:
        _, pick = jax.lax.top_k(-key, P)  # (H, K, L, P) the P smallest distances
    else:
        pick = jnp.broadcast_to(jnp.arange(S), (H, K, L, S))
    take = lambda x: jnp.take_along_axis(x, pick.reshape(*pick.shape, *([1] * (x.ndim - 4))), axis=3)
    mask, d, p, n, f = take(valid), take(dist), take(pos_w), take(normal_w), take(force)
    if S < P:  # fewer candidates than kept contacts: pad
        pad = P - S
        mask = jnp.concatenate([mask, jnp.zeros((H, K, L, pad), bool)], axis=3)
        d = jnp.concatenate([d, jnp.full((H, K, L, pad), jnp.inf, d.dtype)], axis=3)
        p = jnp.concatenate([p, jnp.zeros((H, K, L, pad, 3), p.dtype)], axis=3)
        n = jnp.concatenate([n, jnp.zeros((H, K, L, pad, 3), n.dtype)], axis=3)
        f = jnp.concatenate([f, jnp.zeros((H, K, L, pad), f.dtype)], axis=3)
    C = L * P
    mask, d, f = mask.reshape(H, K, C), d.reshape(H, K, C), f.reshape(H, K, C)
    p, n = p.reshape(H, K, C, 3), n.reshape(H, K, C, 3)
    points_p, normals_p = _to_part_frame(p, n, part_pos_w, part_quat_w)
    return ContactReadout(
        points_p=jnp.where(mask[..., None], points_p, 0.0),
        normals_p=jnp.where(mask[..., None], normals_p, 0.0),
        mask=mask,
        dist=jnp.where(mask, d, 0.0),
        force=jnp.where(mask, f, 0.0),
    )


# ---------------------------------------------------------------------------
# Generic: a contact list (MuJoCo C, MJX-Warp)
# ---------------------------------------------------------------------------


def read_contacts_generic(
    layout: ContactLayout,
    geom,
    dist,
    pos_w,
    normal_w,
    force,
    active,
    part_pos_w,
    part_quat_w,
    world=None,
) -> ContactReadout:
    """Readout of `N` worlds from one flat contact list.

    Args:
      geom: `(M, 2)` geom ids; dist `(M,)`; pos_w, normal_w `(M, 3)` (normal
        from geom[0] to geom[1]); force `(M,)` normal force; active `(M,)` bool
        (slots in use).
      part_pos_w, part_quat_w: `(N, K, 3)`, `(N, K, 4)` part frames per world.
      world: `(M,)` world of each contact (None: all in world 0).

    Returns:
      `ContactReadout` with leading `(N,)`.
    """
    H, K, L, P = layout.num_hands, layout.num_parts, layout.num_links, layout.per_link
    N = part_pos_w.shape[0]
    geom = jnp.asarray(geom).astype(jnp.int32)
    dist = jnp.asarray(dist)
    M = dist.shape[0]
    if M == 0:
        z = jnp.zeros((N, H, K, L * P), dist.dtype)
        return ContactReadout(jnp.zeros((N, H, K, L * P, 3)), jnp.zeros((N, H, K, L * P, 3)), z > 0, z, z)
    geom_link = jnp.asarray(layout.geom_link)
    geom_part = jnp.asarray(layout.geom_part)
    g0, g1 = geom[:, 0], geom[:, 1]
    l0, l1, k0, k1 = geom_link[g0], geom_link[g1], geom_part[g0], geom_part[g1]
    robot_first = (l0 >= 0) & (k1 >= 0)
    robot_second = (l1 >= 0) & (k0 >= 0)
    hl = jnp.where(robot_first, l0, l1)  # h * L + l
    k = jnp.where(robot_first, k1, k0)
    sign = jnp.where(robot_first, 1.0, -1.0)
    world = jnp.zeros((M,), jnp.int32) if world is None else jnp.asarray(world).astype(jnp.int32)
    h, l = hl // L, hl % L
    in_range = (world >= 0) & (world < N)
    valid = (robot_first | robot_second) & jnp.asarray(active) & (dist < layout.dist_threshold) & in_range
    num_seg = N * H * K * L
    seg = jnp.where(valid, ((world * H + h) * K + k) * L + l, num_seg)  # invalid -> overflow segment
    idx = jnp.arange(M)
    remaining = valid
    picks = []
    for _ in range(P):
        key = jnp.where(remaining, dist, jnp.inf)
        best = jax.ops.segment_min(key, seg, num_segments=num_seg + 1)  # (num_seg + 1,)
        is_best = remaining & (key == best[seg])
        chosen = jax.ops.segment_min(jnp.where(is_best, idx, M), seg, num_segments=num_seg + 1)[:num_seg]
        picks.append(chosen)  # (num_seg,) contact index or M (none)
        taken = jnp.zeros((M + 1,), bool).at[chosen].set(True)[:M]  # scatter, O(M)
        remaining = remaining & ~taken
    pick = jnp.stack(picks, axis=-1)  # (num_seg, P)
    found = pick < M
    safe = jnp.where(found, pick, 0)
    pos = jnp.asarray(pos_w)[safe]  # (num_seg, P, 3)
    nrm = jnp.asarray(normal_w)[safe] * sign[safe][..., None]
    shape = (N, H, K, L * P)
    mask = found.reshape(shape)
    d = jnp.where(mask, dist[safe].reshape(shape), 0.0)
    f = jnp.where(mask, jnp.asarray(force)[safe].reshape(shape), 0.0)
    pos = pos.reshape(*shape, 3)
    nrm = nrm.reshape(*shape, 3)
    points_p, normals_p = _to_part_frame(pos, nrm, jnp.asarray(part_pos_w)[:, None], jnp.asarray(part_quat_w)[:, None])
    return ContactReadout(
        points_p=jnp.where(mask[..., None], points_p, 0.0),
        normals_p=jnp.where(mask[..., None], normals_p, 0.0),
        mask=mask,
        dist=d,
        force=f,
    )


@functools.lru_cache(maxsize=None)
def _generic_jit(layout: ContactLayout):
    # One compiled readout per layout (layouts hash by identity) and contact-list bucket size.
    return jax.jit(functools.partial(read_contacts_generic, layout))


def _bucket(n: int) -> int:
    """Padded length of a contact list: powers of two from 16, so `jit` sees few shapes."""
    return max(16, 1 << max(0, int(n) - 1).bit_length())


def read_contacts_mjdata(layout: ContactLayout, model: mujoco.MjModel, data: mujoco.MjData) -> ContactReadout:
    """Readout from MuJoCo C data after `mj_step`/`mj_forward` (unbatched).

    The contact list is padded to a power-of-two length so the jitted readout
    compiles once per size bucket, not once per contact count.
    """
    ncon = int(data.ncon)
    cap = _bucket(ncon)
    con = data.contact
    geom = np.zeros((cap, 2), np.int32)
    dist = np.zeros(cap, np.float32)
    pos = np.zeros((cap, 3), np.float32)
    normal = np.zeros((cap, 3), np.float32)
    force = np.zeros(cap, np.float32)
    active = np.zeros(cap, bool)
    if ncon:
        geom[:ncon] = np.asarray(con.geom[:ncon]).reshape(ncon, 2)
        dist[:ncon] = con.dist[:ncon]
        pos[:ncon] = np.asarray(con.pos[:ncon]).reshape(ncon, 3)
        normal[:ncon] = np.asarray(con.frame[:ncon]).reshape(ncon, 9)[:, :3]
        active[:ncon] = True
        buf = np.zeros(6)
        for i in range(ncon):
            mujoco.mj_contactForce(model, data, i, buf)
            force[i] = buf[0]
    part_pos = np.asarray(data.xpos[layout.part_body_id], np.float32)[None]
    part_quat = np.asarray(data.xquat[layout.part_body_id], np.float32)[None]
    readout = _generic_jit(layout)(
        geom=geom,
        dist=dist,
        pos_w=pos,
        normal_w=normal,
        force=force,
        active=active,
        part_pos_w=part_pos,
        part_quat_w=part_quat,
    )
    return jax.tree_util.tree_map(lambda x: x[0], readout)


# ---------------------------------------------------------------------------
# MJX-Warp: one buffer for all worlds
# ---------------------------------------------------------------------------


def _warp_readout_fn(layout: ContactLayout):
    """A `custom_vmap` readout over MJX-Warp's shared contact buffer.

    Inside `jax.vmap` the Warp contact fields are *not* batched (one buffer of
    `naconmax` contacts for all worlds, with `worldid` per contact) while body
    poses are; the vmap rule therefore sees the whole batch and scatters every
    contact to its world. Unbatched, the single world is world 0.
    """

    @jax.custom_batching.custom_vmap
    def readout(geom, dist, pos_w, normal_w, worldid, nacon, part_pos_w, part_quat_w):
        active = jnp.arange(dist.shape[0]) < nacon.reshape(-1)[0]
        out = read_contacts_generic(
            layout, geom, dist, pos_w, normal_w, jnp.zeros_like(dist), active, part_pos_w[None], part_quat_w[None], worldid
        )
        return jax.tree_util.tree_map(lambda x: x[0], out)

    @readout.def_vmap
    def rule(axis_size, in_batched, geom, dist, pos_w, normal_w, worldid, nacon, part_pos_w, part_quat_w):
        if any(in_batched[:6]):
            raise ValueError(
                "MJX-Warp contact readout: the contact buffer is batched (nested vmap over Warp data?); "
                "vmap the env once over all worlds"
            )
        n = axis_size
        part_pos_w = part_pos_w if in_batched[6] else jnp.broadcast_to(part_pos_w, (n, *part_pos_w.shape))
        part_quat_w = part_quat_w if in_batched[7] else jnp.broadcast_to(part_quat_w, (n, *part_quat_w.shape))
        active = jnp.arange(dist.shape[0]) < nacon.reshape(-1)[0]
        out = read_contacts_generic(
            layout, geom, dist, pos_w, normal_w, jnp.zeros_like(dist), active, part_pos_w, part_quat_w, worldid
        )
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return readout


def read_contacts_warp(layout: ContactLayout, data) -> ContactReadout:
    """Readout of one env from MJX-Warp data (vmapped: every world at once). No forces (zeros)."""
    d = data._impl
    fn = _warp_readout_fn(layout)
    return fn(
        d.contact__geom,
        d.contact__dist,
        d.contact__pos,
        d.contact__frame[:, 0],
        d.contact__worldid,
        d.nacon,
        data.xpos[layout.part_body_id],
        data.xquat[layout.part_body_id],
    )


# ---------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------


def robot_hand_links(robot: str) -> tuple[tuple[str, ...], ...]:
    """The contact-link lists `(H, L)` of a robot of `robots.registry` (left hand first)."""
    if robot == "g1_dex3":
        from robots.g1_dex3 import constants as g1

        return tuple(tuple(h) for h in g1.HAND_CONTACT_LINKS)
    if robot == "sharpa_bimanual":
        from robots.sharpa import constants as sharpa

        return tuple(tuple(sharpa.CONTACT_LINKS[side]) for side in sharpa.SIDES)
    raise KeyError(f"robot {robot!r} has no hand contact links here; expected 'g1_dex3' or 'sharpa_bimanual'")


def scene_contact_layout(model: mujoco.MjModel, scene, per_link: int = 1, dist_threshold: float = 0.0) -> ContactLayout:
    """The readout layout of a `wbm.sim.scene.SceneSpec`: its robot's hands x every object part (demo order).

    Parts are the objects' parts flattened in order (object 0's parts, then
    object 1's, ...), the `K` axis of demo files (`wbm.geometry.spec`).
    """
    if scene.robot is None:
        raise ValueError("scene_contact_layout: the scene has no robot (SceneSpec.robot is None)")
    parts = tuple(part_body_name(o, p) for o in scene.objects for p in o.parts)
    return build_contact_layout(model, robot_hand_links(scene.robot), parts, per_link, dist_threshold)
