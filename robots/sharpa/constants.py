"""Names and numbers of the Sharpa Wave hands and the bimanual configuration.

Joint, body and site names mirror `sharpa_wave_kinematics.json` (a test asserts they
match the compiled model and the facts file); the kinematic and dynamic numbers of
the hand live only in that file. What is here is what the facts file does not hold:
the wrist controller, the simulation rates and solver options of the CHORD release
(`facts/reference_numbers.md`), and the collision primitives we fit to the palm.

Order of every tuple is the order used in action vectors and files: left hand
first, fingers thumb, index, middle, ring, pinky, joints proximal to distal (the
MJCF's tree order).

Hand frame (the palm body `<side>_hand_C_MC`, origin at the wrist): +z points from
the wrist to the fingers, +x out of the palm (fingers flex toward +x), the thumb
sits at -y on the left hand and at +y on the right hand (the right hand is the
left mirrored in y).
"""

from __future__ import annotations

import math

SIDES = ("left", "right")
FINGERS = ("thumb", "index", "middle", "ring", "pinky")

# ---------------------------------------------------------------------------------------
# Joints (22 per hand) and actuators.

_JOINT_SUFFIXES = (
    "thumb_CMC_FE",
    "thumb_CMC_AA",
    "thumb_MCP_FE",
    "thumb_MCP_AA",
    "thumb_IP",
    "index_MCP_FE",
    "index_MCP_AA",
    "index_PIP",
    "index_DIP",
    "middle_MCP_FE",
    "middle_MCP_AA",
    "middle_PIP",
    "middle_DIP",
    "ring_MCP_FE",
    "ring_MCP_AA",
    "ring_PIP",
    "ring_DIP",
    "pinky_CMC",
    "pinky_MCP_FE",
    "pinky_MCP_AA",
    "pinky_PIP",
    "pinky_DIP",
)
JOINT_NAMES = {side: tuple(f"{side}_{s}" for s in _JOINT_SUFFIXES) for side in SIDES}
NUM_HAND_JOINTS = len(_JOINT_SUFFIXES)  # 22
# Finger position actuators carry their joint's name (as in the MJCF).
FINGER_ACTUATORS = JOINT_NAMES

# ---------------------------------------------------------------------------------------
# Bodies and sites.

PALM_BODIES = {side: f"{side}_hand_C_MC" for side in SIDES}  # hand root; origin = wrist
WRIST_BODIES = PALM_BODIES  # the floating wrist moves the palm body itself
WRIST_SITES = {side: f"{side}_wrist_site" for side in SIDES}  # at the palm origin
FINGERTIP_SITES = {side: tuple(f"{side}_{f}_fingertip" for f in FINGERS) for side in SIDES}
DISTAL_BODIES = {side: tuple(f"{side}_{f}_DP" for f in FINGERS) for side in SIDES}

# Every body that carries a collision geom, i.e. every link a contact can be read on.
# The contact readout (wbm/sim) reports contacts per link in this order.
_CONTACT_LINK_SUFFIXES = (
    "hand_C_MC",  # palm
    "pinky_MC",  # pinky metacarpal (the ulnar side of the palm)
    "thumb_CMC_VL",
    "thumb_MC",
    "thumb_PP",
    "thumb_DP",
    "index_MCP_VL",
    "index_PP",
    "index_MP",
    "index_DP",
    "middle_MCP_VL",
    "middle_PP",
    "middle_MP",
    "middle_DP",
    "ring_MCP_VL",
    "ring_PP",
    "ring_MP",
    "ring_DP",
    "pinky_MCP_VL",
    "pinky_PP",
    "pinky_MP",
    "pinky_DP",
)
CONTACT_LINKS = {side: tuple(f"{side}_{s}" for s in _CONTACT_LINK_SUFFIXES) for side in SIDES}

# ---------------------------------------------------------------------------------------
# Floating wrists (bimanual configuration).
#
# Each palm body gets a free joint driven by six motors whose ctrl is the world-frame
# wrench at the wrist origin: [fx, fy, fz] (N) and [tx, ty, tz] (N m). The controller
# that computes it is `robots.sharpa.wrist_control` (numpy reference; the jnp one lives
# in wbm/sim).

WRIST_JOINTS = {side: f"{side}_wrist_freejoint" for side in SIDES}
WRIST_ACTUATORS = {
    side: tuple(f"{side}_wrist_{kind}_{axis}" for kind in ("force", "torque") for axis in "xyz") for side in SIDES
}

# CHORD release (facts/reference_numbers.md): "wrist controller: force/torque tracking,
# kp 25, torque limit 45". How we read it (robots.sharpa.wrist_control): kp is the gain
# from pose error to a velocity command (1/s), tracked in one physics step by a wrench
# that the hand's inertia turns into exactly that velocity change; with kp * dt =
# 25 * 0.01 = 0.25 the closed loop is critically damped. The limit clamps each of the
# six wrench components (N for forces, N m for torques); the wrist motors' ctrlrange
# enforces the same clamp in the model.
WRIST_KP = 25.0  # 1/s
WRIST_FORCE_LIMIT = 45.0  # N, per axis (the release names one limit for the wrist wrench)
WRIST_TORQUE_LIMIT = 45.0  # N m, per axis
# The arm that would hold a real Sharpa hand carries its weight: every hand body has
# MuJoCo gravity compensation in the bimanual model, so the wrist controller has no
# gravity term. Objects feel gravity as usual.
HAND_GRAVCOMP = 1.0

# Default wrist poses in the world: palms down (hand +x -> world -z), fingers forward
# (hand +z -> world +x), 0.3 m apart with the thumbs toward the middle. A rotation of
# +90 deg about world y.
DEFAULT_WRIST_POS_W = {"left": (0.0, 0.15, 0.3), "right": (0.0, -0.15, 0.3)}
DEFAULT_WRIST_QUAT_W = {side: (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0) for side in SIDES}

# Open hand: every joint at 0 (fingers straight, thumb at its CMC zero), which is inside
# or on the boundary of every joint range (tests check it). Residual-RL resets open the
# fingers toward this pose.
DEFAULT_OPEN_JOINT_POS = {side: tuple(0.0 for _ in _JOINT_SUFFIXES) for side in SIDES}

# ---------------------------------------------------------------------------------------
# Simulation rates and solver options (CHORD release, facts/reference_numbers.md).
# They replace the Menagerie MJCF's own options (elliptic cone, impratio 10).

CONTROL_HZ = 20.0
PHYSICS_SUBSTEPS = 5
PHYSICS_DT = 1.0 / (CONTROL_HZ * PHYSICS_SUBSTEPS)  # 0.01 s
INTEGRATOR = "implicitfast"
CONE = "pyramidal"
IMPRATIO = 20.0

# ---------------------------------------------------------------------------------------
# Collision primitives of our own (the facts give capsule fits for the phalanges only).
#
# Palm and pinky metacarpal: the MJCF collides them with meshes (a 32-piece convex
# decomposition of the palm, one mesh for the pinky metacarpal). We replace them by
# capsules sized to the Menagerie palm pieces' extents in the palm frame (measured
# from sharpa_wave/assets/left/palm/*.obj: x in [-0.018, 0.026], y in [-0.043, 0.018],
# z in [0.005, 0.080]; the pinky metacarpal covers y in [0.018, 0.044]), close to the
# three-capsule palm of the Sharpa primitive URDF. Capsules rather than boxes because
# MJX (impl="jax") has no box-cylinder collision and objects may be cylinders.
#
# Each entry: (name suffix, body suffix, radius, fromto) with fromto the two capsule
# end points **in the left palm frame with the hand open**; the builder moves them into
# the owning body's frame through the facts' body poses, and mirrors y for the right.
PALM_CAPSULES = (
    ("palm_radial_collision", "hand_C_MC", 0.021, (0.003, -0.022, 0.026, 0.003, -0.022, 0.064)),
    ("palm_ulnar_collision", "hand_C_MC", 0.021, (0.003, -0.002, 0.026, 0.003, -0.002, 0.064)),
    ("pinky_MC_collision", "pinky_MC", 0.016, (0.002, 0.030, 0.040, 0.002, 0.030, 0.066)),
)
# (The facts' knuckle fits, MCP_VL and thumb CMC_VL, are cylinders. MJX has no
# box-cylinder collision, so the builder turns each into a sphere of the cylinder's
# radius at its centre: it covers the round face and overhangs the flat faces by r - h.)

# The thumb MCP link carries 80 mg and no geometry; its inertia (not in the MJCF, which
# derives it from a mesh) is that of a uniform sphere of this radius at the body origin.
THUMB_MCP_VL_INERTIA_RADIUS = 0.006  # m

# ---------------------------------------------------------------------------------------
# URDF (retargeting) extras the facts file does not hold.
#
# Joint velocity limits per joint class, rad/s, from the upstream Sharpa URDF
# (sharpa-robotics/sharpa-urdf-usd-xml, as shipped in the public dexmachina-sharpa
# assets `left_sharpa_wave_primitive.urdf`).
JOINT_VELOCITY_LIMITS = {
    "CMC_joint": 11.84076833,
    "PCMC_joint": 35.07416159,
    "MCP_joint": 16.07692878,
    "PIP_joint": 11.61831603,
    "DIP_joint": 14.66594768,
}

# ---------------------------------------------------------------------------------------
# Self-collision (hand-hand and inter-finger) as explicit MuJoCo <pair>s.
# The release keeps hand self-collision on. MJX (impl="jax") has no broadphase: it
# evaluates every candidate pair every step, and all-pairs would be 529 hand-hand plus
# 2 x 160 inter-finger pairs (x11 the 48 robot-object/table pairs of box_lift). We keep
# the pairs that can meet: each hand's palm capsules and fingertips against the other
# hand's (7 x 7 = 49), and within a hand the two distal links of neighbouring fingers
# (thumb-index, index-middle, middle-ring, ring-pinky) and of the thumb against the
# middle finger (5 x 4 = 20 per hand). Cost measured in docs/benchmarks.md
# ("Sharpa hand self-collision").

HAND_HAND_GEOMS = {
    side: (f"{side}_palm_radial_collision", f"{side}_palm_ulnar_collision")
    + tuple(f"{side}_{f}_fingertip_collision" for f in FINGERS)
    for side in SIDES
}
"""Per hand, the geoms that collide with the other hand's."""

FINGER_DISTAL_GEOMS = {
    side: {
        f: ((f"{side}_thumb_PP_fit" if f == "thumb" else f"{side}_{f}_MP_fit"), f"{side}_{f}_fingertip_collision")
        for f in FINGERS
    }
    for side in SIDES
}
"""Per hand and finger, the two distal link geoms (thumb: proximal and tip; others: middle and tip)."""

INTER_FINGER_PAIRS = (("thumb", "index"), ("index", "middle"), ("middle", "ring"), ("ring", "pinky"), ("thumb", "middle"))
"""Finger pairs of one hand whose distal geoms collide."""
