"""Hand–object contacts from hand keypoints and object geometry (paper appendix D).

A hand has C = 38 contact *probes*: points on its bones, 6 per finger (the
middle and the distal end of each of its three bones, so the fingertip is
one of them), then 8 on the palm (the middle and the end of the wrist -> MCP
bones of the four fingers; the palm carries much of a power grasp). A probe is in contact with a part when its distance to the
part surface is below 2 cm (facts: "fingertip-to-object distance < 2 cm";
extended from the fingertips to points along the phalanges, so power grasps
keep their finger-pad contacts). A contact is stored as the closest point on
the part surface and the surface normal pointing into the part, both in the
part frame.

Pipeline (`extract_contacts`): raw per-frame threshold -> bridging of breaks
up to 15 frames per probe (a bridged frame keeps the last contact point in
the part frame, which is exact for a rigid grasp) -> per-frame majority vote
over objects when a hand touches several (the object with most probes wins).
`segment_clips` cuts a long recording into clips at contact boundaries.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wbm.geometry.distance import part_surface_query
from wbm.geometry.kinematics import flat_parts, part_object_index
from wbm.math import transform_point_inv

CONTACT_DISTANCE = 0.02  # m (facts: appendix D)
BRIDGE_FRAMES = 15  # breaks up to this many frames are bridged (facts: appendix D)

# Bones of each finger as keypoint pairs (MANO order), thumb -> pinky.
FINGER_BONES = tuple(((b, b + 1), (b + 1, b + 2), (b + 2, b + 3)) for b in (1, 5, 9, 13, 17))
PALM_BONES = ((0, 5), (0, 9), (0, 13), (0, 17))
PROBE_FRACS = (0.5, 1.0)
_BONES = [bone for finger in FINGER_BONES for bone in finger] + list(PALM_BONES)
PROBE_BONES = np.array([bone for bone in _BONES for _ in PROBE_FRACS], dtype=np.int32)  # (38, 2)
PROBE_BONE_FRACS = np.array([f for _ in _BONES for f in PROBE_FRACS], dtype=np.float32)  # (38,)
NUM_PROBES = len(PROBE_BONES)
PROBE_FINGER = np.concatenate([np.repeat(np.arange(5), 6), np.full(8, 5)])  # (38,) finger of each probe; thumb 0, palm 5
FINGERTIP_PROBES = np.array([6 * f + 5 for f in range(5)])  # (5,) probe index of each fingertip


def probe_points(keypoints, bones=PROBE_BONES, fracs=PROBE_BONE_FRACS) -> np.ndarray:
    """Probe positions `(..., C, 3)` from keypoints `(..., 21, 3)` (same frame)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    a = kp[..., bones[:, 0], :]
    b = kp[..., bones[:, 1], :]
    return a + np.asarray(fracs, dtype=np.float64)[:, None] * (b - a)


@dataclasses.dataclass(frozen=True)
class Contacts:
    """Contacts of two hands with K parts over T frames, C slots.

    Attributes:
      pos: `(T, 2, K, C, 3)` contact point on the part surface, part frame.
      normal: `(T, 2, K, C, 3)` unit normal into the part, part frame.
      mask: `(T, 2, K, C)` bool.
      distance: `(T, 2, K, C)` probe-to-surface signed distance (m) of the raw query.
    """

    pos: np.ndarray
    normal: np.ndarray
    mask: np.ndarray
    distance: np.ndarray


def query_contacts(probes_w, part_pos_w, part_quat_w, parts, threshold: float = CONTACT_DISTANCE) -> Contacts:
    """Raw per-frame contacts: probes within `threshold` of each part surface.

    Args:
      probes_w: `(T, 2, C, 3)` probe points, world.
      part_pos_w: `(T, K, 3)`, part_quat_w: `(T, K, 4)` part poses, world.
      parts: the K `PartSpec`s.
    """
    probes_w = np.asarray(probes_w, dtype=np.float64)
    T, H, C, _ = probes_w.shape
    K = len(parts)
    pos = np.zeros((T, H, K, C, 3))
    normal = np.zeros((T, H, K, C, 3))
    dist = np.zeros((T, H, K, C))
    for k, part in enumerate(parts):
        p = np.asarray(part_pos_w, dtype=np.float64)[:, None, None, k]  # (T, 1, 1, 3)
        q = np.asarray(part_quat_w, dtype=np.float64)[:, None, None, k]
        x_p = np.asarray(transform_point_inv(p, q, probes_w))  # (T, 2, C, 3) part frame
        res = part_surface_query(part, x_p)
        pos[:, :, k] = res.closest
        normal[:, :, k] = -res.normal  # into the object
        dist[:, :, k] = res.distance
    mask = dist < threshold
    return Contacts(pos=pos, normal=normal, mask=mask, distance=dist)


def bridge_breaks(mask, max_gap: int = BRIDGE_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """Fill runs of False of length <= `max_gap` between two True frames, along axis 0.

    Args:
      mask: `(T, ...)` bool.

    Returns:
      `bridged (T, ...)` bool and `source (T, ...)` int: for every True frame of
      `bridged`, the frame whose contact it holds (itself, or the last contact
      frame before a bridged gap); -1 elsewhere.
    """
    mask = np.asarray(mask, dtype=bool)
    T = mask.shape[0]
    idx = np.arange(T).reshape((T,) + (1,) * (mask.ndim - 1))
    # Last True frame at or before t, and next True frame at or after t.
    last = np.maximum.accumulate(np.where(mask, idx, -1), axis=0)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(mask, idx, T), axis=0), axis=0), axis=0)
    gap = nxt - last - 1  # length of the False run containing t (when both ends exist)
    fill = ~mask & (last >= 0) & (nxt < T) & (gap <= max_gap)
    bridged = mask | fill
    source = np.where(mask, idx, np.where(fill, last, -1))
    return bridged, source


def majority_vote(mask, part_object: np.ndarray, num_objects: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and hand, keep only the contacts with the object holding most contact slots.

    Args:
      mask: `(T, 2, K, C)` bool.
      part_object: `(K,)` object index of each part.

    Returns:
      the filtered mask `(T, 2, K, C)` and the chosen object `(T, 2)` (-1: no contact).
      Ties go to the object chosen in the previous frame, else the lower index.
    """
    counts = np.stack([mask[:, :, part_object == o].sum(axis=(-1, -2)) for o in range(num_objects)], -1)  # (T, 2, O)
    T = mask.shape[0]
    chosen = np.full((T, mask.shape[1]), -1, dtype=np.int64)
    for t in range(T):
        for h in range(mask.shape[1]):
            c = counts[t, h]
            if c.max() == 0:
                continue
            best = np.flatnonzero(c == c.max())
            prev = chosen[t - 1, h] if t > 0 else -1
            chosen[t, h] = prev if prev in best else best[0]
    keep = part_object[None, None, :] == chosen[:, :, None]  # (T, 2, K)
    return mask & keep[..., None], chosen


def extract_contacts(
    keypoints_w,
    part_pos_w,
    part_quat_w,
    objects,
    threshold: float = CONTACT_DISTANCE,
    bridge: int = BRIDGE_FRAMES,
) -> Contacts:
    """Contacts of both hands from MANO keypoints and object poses (full pipeline).

    Args:
      keypoints_w: `(T, 2, 21, 3)` hand keypoints, world.
      part_pos_w: `(T, K, 3)`, part_quat_w: `(T, K, 4)` part poses, world.
      objects: the demo's `ObjectSpec`s (their parts flattened are the K parts).
    """
    raw = query_contacts(probe_points(keypoints_w), part_pos_w, part_quat_w, flat_parts(objects), threshold)
    bridged, source = bridge_breaks(raw.mask, bridge)  # (T, 2, K, C)
    src = np.maximum(source, 0)
    t_, h_, k_, c_ = np.indices(bridged.shape, sparse=True)
    pos = raw.pos[src, h_, k_, c_]
    normal = raw.normal[src, h_, k_, c_]
    mask, _ = majority_vote(bridged, part_object_index(objects), len(objects))
    pos = np.where(mask[..., None], pos, 0.0)
    normal = np.where(mask[..., None], normal, 0.0)
    return Contacts(pos=pos, normal=normal, mask=mask, distance=raw.distance)


def contact_object(mask, part_object: np.ndarray) -> np.ndarray:
    """`(T, 2)` object each hand touches in each frame (-1: none; the most slots wins)."""
    num_objects = int(part_object.max()) + 1
    _, chosen = majority_vote(np.asarray(mask, dtype=bool), part_object, num_objects)
    return chosen


@dataclasses.dataclass(frozen=True)
class Clip:
    """A clip `[start, end)` of a recording and its contact segments.

    Attributes:
      start, end: frame range, end exclusive.
      segments: `((start, end, (left_object, right_object)), ...)`: runs of
        frames inside the clip with a constant object per hand (-1: free hand).
    """

    start: int
    end: int
    segments: tuple[tuple[int, int, tuple[int, int]], ...]


def segment_clips(contact_obj, pad: int = 15, min_gap: int = 30) -> list[Clip]:
    """Cut a recording into clips at contact boundaries.

    A clip covers one stretch of hand–object contact activity: contact frames
    (either hand touching anything) separated by fewer than `min_gap`
    contact-free frames belong to the same clip; each clip is widened by `pad`
    frames of approach and retreat on both sides (never overlapping the next
    clip). Inside a clip, segments are the runs of a constant
    (left object, right object) assignment.

    Args:
      contact_obj: `(T, 2)` object per hand and frame, -1 for none (`contact_object`).
    """
    contact_obj = np.asarray(contact_obj)
    T = contact_obj.shape[0]
    active = np.flatnonzero((contact_obj >= 0).any(axis=1))
    if active.size == 0:
        return []
    groups = []
    start = prev = int(active[0])
    for t in active[1:]:
        t = int(t)
        if t - prev - 1 >= min_gap:
            groups.append((start, prev + 1))
            start = t
        prev = t
    groups.append((start, prev + 1))
    clips = []
    for i, (s, e) in enumerate(groups):
        lo = max(0, s - pad) if i == 0 else max(s - pad, (groups[i - 1][1] + s) // 2)
        hi = min(T, e + pad) if i == len(groups) - 1 else min(e + pad, (e + groups[i + 1][0]) // 2)
        segs = []
        seg_start = lo
        for t in range(lo + 1, hi + 1):
            if t == hi or tuple(contact_obj[t]) != tuple(contact_obj[seg_start]):
                segs.append((seg_start, t, (int(contact_obj[seg_start, 0]), int(contact_obj[seg_start, 1]))))
                seg_start = t
        clips.append(Clip(start=lo, end=hi, segments=tuple(segs)))
    return clips


def contact_events(mask) -> list[tuple[int, int]]:
    """Onset/offset frame pairs `[(start, end), ...]` of a per-frame contact signal `(T,)`."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))
