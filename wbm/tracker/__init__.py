"""The pretrained-style G1 whole-body tracker: one policy that tracks any G1 reference in MJX.

Modules (heavy ones import jax/mujoco; `config` imports nothing heavy; the commands are `wbm.commands.tracker`):

* `config` — frozen dataclass configs (`tracker_config()`), defaults from BeyondMimic/mjlab.
* `reference` — the motion library as a flat 50 Hz frame table (`ReferenceTable`) and its
  start/length index; `reference_window` for the policy's future frames.
* `observations` — the policy and critic observation builders, pure jnp (`policy_observation`).
* `terms` — reward kernels and terminations of the BeyondMimic set, pure jnp.
* `sampling` — adaptive (clip, start frame) sampling from per-bin failure rates.
* `task` — `TrackingEnv`, the MJX task (G1 + floor, feet-only collisions).
* `policy` — `TrackerPolicy`: the shipped policy for other tasks (`build_obs`, `policy`).
* `train` — `train_tracker` (chunked, resumable), curves, export of the shipped checkpoint.
* `evaluate` — held-out evaluation in MJX and MuJoCo C, rollouts and a markdown table.
"""
