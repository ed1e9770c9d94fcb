"""Statistics of a demonstration: horizon, contact events, segments, Ferrari–Canny epsilon.

The epsilon is computed from the *human* wrench matrix: every contact of a
frame on a part (both hands together, and each hand alone) becomes the
primitive wrenches of its friction cone (`wbm.rewards.wrench`, release
defaults mu = 0.1, 8 edges plus the normal, torques divided by the part's
bounding radius), and epsilon is the minimum of their support over 512
directions sampled once per part.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wbm.demo.contacts import contact_events, contact_object, segment_clips
from wbm.demo.format import Demo
from wbm.fileio import atomic_path, check_file_target
from wbm.geometry.kinematics import part_object_index
from wbm.rewards.wrench import ferrari_canny_epsilon, primitive_wrenches, sample_basis

NUM_DIRECTIONS = 512
FRICTION_MU = 0.1  # facts: release default of the cone
NUM_EDGES = 8


@dataclasses.dataclass(frozen=True)
class DemoStats:
    """Summary of one demo.

    Attributes:
      num_frames, fps, duration: horizon (frames, Hz, s).
      contact_frames: `(2,)` frames in which each hand touches anything.
      contact_events: per hand, `[(start, end), ...]` frame ranges of contact.
      segment_durations: seconds of each (left object, right object) segment with contact.
      segments: `[(start, end, (left_object, right_object)), ...]`.
      epsilon: `(T, K)` Ferrari–Canny epsilon of both hands' contacts per part (0 without closure).
      epsilon_hand: `(T, 2, K)` the same per hand.
      touched: `(T, K)` bool, frames in which either hand touches the part.
      part_names: the K part names.
    """

    num_frames: int
    fps: float
    duration: float
    contact_frames: np.ndarray
    contact_events: tuple[list[tuple[int, int]], list[tuple[int, int]]]
    segment_durations: np.ndarray
    segments: list[tuple[int, int, tuple[int, int]]]
    epsilon: np.ndarray
    epsilon_hand: np.ndarray
    touched: np.ndarray
    part_names: tuple[str, ...]


def human_epsilon(demo: Demo, num_directions: int = NUM_DIRECTIONS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Ferrari–Canny epsilon from the demo's contacts: `(T, K)` both hands, `(T, 2, K)` per hand."""
    import jax
    import jax.numpy as jnp

    T, H, K, C = demo.contact_mask.shape
    rc = np.array([p.bounding_radius() for p in demo.parts()], dtype=np.float32)  # (K,)
    basis = sample_basis(jax.random.PRNGKey(seed), num_directions, jnp.asarray(rc))  # (K, B, 6)
    pos = jnp.asarray(demo.contact_pos, dtype=jnp.float32)  # (T, 2, K, C, 3)
    nrm = jnp.asarray(demo.contact_normal, dtype=jnp.float32)
    mask = jnp.asarray(demo.contact_mask)
    w, wm = primitive_wrenches(pos, nrm, mask, FRICTION_MU, NUM_EDGES, jnp.asarray(rc)[None, None, :])  # (T, 2, K, M, 6)
    basis_h = basis[None, None]  # (1, 1, K, B, 6)
    eps_hand = ferrari_canny_epsilon(basis_h, w, wm)  # (T, 2, K)
    w_both = jnp.concatenate([w[:, 0], w[:, 1]], axis=-2)  # (T, K, 2M, 6)
    wm_both = jnp.concatenate([wm[:, 0], wm[:, 1]], axis=-1)
    eps = ferrari_canny_epsilon(basis[None], w_both, wm_both)  # (T, K)
    return np.asarray(eps), np.asarray(eps_hand)


def demo_stats(demo: Demo) -> DemoStats:
    part_obj = part_object_index(demo.objects)
    obj = contact_object(demo.contact_mask, part_obj)  # (T, 2)
    touching = obj >= 0
    clips = segment_clips(obj, pad=0, min_gap=1)
    segments = [s for c in clips for s in c.segments if max(s[2]) >= 0]
    eps, eps_hand = human_epsilon(demo)
    return DemoStats(
        num_frames=demo.num_frames,
        fps=demo.fps,
        duration=demo.duration,
        contact_frames=touching.sum(axis=0),
        contact_events=(contact_events(touching[:, 0]), contact_events(touching[:, 1])),
        segment_durations=np.array([(e - s) / demo.fps for s, e, _ in segments]),
        segments=segments,
        epsilon=eps,
        epsilon_hand=eps_hand,
        touched=demo.contact_mask.any(axis=(1, 3)),
        part_names=tuple(p.name for p in demo.parts()),
    )


def save_epsilon_histogram(stats: DemoStats, path, title: str = "") -> None:
    """PNG histogram of the per-frame epsilon of each part over the frames it is touched (atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = check_file_target(path)  # before drawing: a folder named as output is an error naming it
    fig, ax = plt.subplots(figsize=(6, 3.5))
    top = max(float(stats.epsilon.max()), 1e-3)
    bins = np.linspace(0.0, top * 1.05, 31)
    for k, name in enumerate(stats.part_names):
        e = stats.epsilon[stats.touched[:, k], k]
        if e.size == 0:
            continue
        ax.hist(e, bins=bins, alpha=0.6, label=f"{name}: closure in {np.mean(e > 0) * 100:.0f} % of {e.size} contact frames")
    ax.set_xlabel("Ferrari–Canny epsilon (both hands, 512 directions)")
    ax.set_ylabel("contact frames")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png", dpi=100)
    finally:
        plt.close(fig)
