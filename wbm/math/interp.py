"""Resampling time-major trajectories `(T, ...)` to a new frame rate; minimum-jerk time scaling of keyframes."""

from __future__ import annotations

import numpy as np

from wbm.math.quat import quat_normalize, quat_slerp


def _sample_times(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    duration = (num_frames - 1) / fps_in
    num_out = int(np.floor(duration * fps_out + 1e-9)) + 1
    return np.arange(num_out) / fps_out


def _bracket(times_out: np.ndarray, num_frames: int, fps_in: float):
    u = times_out * fps_in
    i0 = np.clip(np.floor(u).astype(np.int64), 0, num_frames - 1)
    i1 = np.clip(i0 + 1, 0, num_frames - 1)
    return i0, i1, (u - i0).astype(np.float64)


def resample_linear(x, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear interpolation of `x (T, ...)` sampled at `fps_in` onto a grid at
    `fps_out` covering the same duration: `(T', ...)`, T' = floor((T-1) fps_out/fps_in) + 1.
    """
    x = np.asarray(x)
    i0, i1, w = _bracket(_sample_times(x.shape[0], fps_in, fps_out), x.shape[0], fps_in)
    w = w.reshape((-1,) + (1,) * (x.ndim - 1))
    return ((1.0 - w) * x[i0] + w * x[i1]).astype(x.dtype)


def resample_quat(q, fps_in: float, fps_out: float) -> np.ndarray:
    """Slerp resampling of wxyz quaternions `q (T, ..., 4)`; see `resample_linear`."""
    q = np.asarray(q)
    i0, i1, w = _bracket(_sample_times(q.shape[0], fps_in, fps_out), q.shape[0], fps_in)
    w = np.broadcast_to(w.reshape((-1,) + (1,) * (q.ndim - 2)), (len(w),) + q.shape[1:-1])
    out = quat_slerp(q[i0], q[i1], w)
    return np.asarray(quat_normalize(out)).astype(q.dtype)


def min_jerk(u) -> np.ndarray:
    """Minimum-jerk time scaling `s(u) = 10u^3 - 15u^4 + 6u^5` of `u` clipped to [0, 1]: 0 -> 1 with zero
    velocity and acceleration at both ends."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def min_jerk_segments(times, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For keyframe times `times (K,)` (ascending) and query times `t (T,)`: the segment's start and end keyframe
    indices `(T,)` and the minimum-jerk blend `(T,)` between them (held at the first keyframe before it and at the
    last after it; with a single keyframe both indices are 0 and the blend 0)."""
    tk = np.asarray(times, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if len(tk) == 1:
        zeros = np.zeros(t.shape, dtype=np.int64)
        return zeros, zeros, np.zeros(t.shape)
    i1 = np.clip(np.searchsorted(tk, t, side="right"), 1, len(tk) - 1)
    i0 = i1 - 1
    return i0, i1, min_jerk((t - tk[i0]) / np.maximum(tk[i1] - tk[i0], 1e-9))
