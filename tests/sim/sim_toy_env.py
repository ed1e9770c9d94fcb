"""A small MJX task on the finger-box scene: every hook of `MjxEnv` in ~60 lines.

Two sphere fingertips squeeze a free box; the action nudges the finger
targets; the VOC holds the box at its initial pose with the curriculum's
`voc_scale`; the reward keeps the box in place.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from sim_scenes import finger_box_spec, squeeze_ctrl
from xla_effort import FAST_COMPILE
from wbm.sim.contacts import build_contact_layout
from wbm.sim.env import Applied, Evaluation, InitialState, MjxEnv, PhysicsConfig
from wbm.rl.env import autoreset_step
from wbm.sim.voc import VocTarget, build_voc_layout, effective_scale, sharpa_voc_config, target_from_qpos, voc_forces

HANDS = (("left_finger", "left_knuckle"), ("right_finger", "right_knuckle"))
PARTS = ("box",)
ACTION_SCALE = 0.005  # m of finger target per unit action


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ToyTaskInfo:
    target: VocTarget


class FingerBoxEnv(MjxEnv):
    def __init__(self, physics: PhysicsConfig = PhysicsConfig(substeps=4), episode_steps: int = 50, randomization=None,
                 gravity: bool = True, finger_kp: float = 500.0):
        model = finger_box_spec(gravity=gravity, floor=True, finger_kp=finger_kp).compile()
        layout = build_contact_layout(model, HANDS, PARTS)
        super().__init__(model, physics, action_size=2, episode_steps=episode_steps, contact_layout=layout,
                         randomization=randomization)
        self.voc_layout = build_voc_layout(self.mj_model, PARTS)
        self.voc = sharpa_voc_config()
        self.qpos0 = np.asarray(self.mj_model.qpos0, np.float32)

    def default_curriculum(self):
        return {"voc_scale": jnp.asarray(1.0, jnp.float32)}

    def initial_state(self, key, curriculum):
        qpos = jnp.asarray(self.qpos0)
        # Slide joints start 0-3 mm toward the box (a random but contact-free start).
        qpos = qpos.at[7:9].add(jax.random.uniform(key, (2,), maxval=0.003))
        task = ToyTaskInfo(target=target_from_qpos(self.voc_layout, self.qpos0))
        return InitialState(qpos=qpos, qvel=jnp.zeros(self.mj_model.nv), ctrl=jnp.asarray(squeeze_ctrl(), jnp.float32), task=task)

    def control(self, info, action, curriculum, key):
        ctrl = jnp.asarray(squeeze_ctrl(), jnp.float32) + ACTION_SCALE * jnp.clip(action, -1.0, 1.0)
        if info.params is not None:
            ctrl = ctrl + info.params.joint_offset
        return ctrl, info

    def substep_control(self, sub, ctrl, info, curriculum):
        scale = effective_scale(self.voc, curriculum["voc_scale"], info.step)
        xfrc, qfrc = voc_forces(self.voc_layout, self.voc, sub.qpos, sub.qvel, info.task.target, scale)
        return Applied(ctrl=ctrl, xfrc_applied=xfrc, qfrc_applied=qfrc)

    def observe(self, view, info, curriculum):
        c = view.contacts
        policy = jnp.concatenate([view.qpos, view.qvel, c.mask.reshape(-1).astype(jnp.float32), c.points_p.reshape(-1)])
        return {"policy": policy, "critic": jnp.concatenate([policy, c.force.reshape(-1)])}

    def evaluate(self, view, info, action, curriculum):
        err = jnp.linalg.norm(view.qpos[:3] - info.task.target.root_pos_w[0])
        hold = jnp.exp(-err / 0.01)
        effort = -0.01 * jnp.sum(jnp.square(action))
        return Evaluation(
            reward=hold + effort,
            terms={"hold": hold, "effort": effort},
            terminated=err > 0.1,
            truncated=jnp.asarray(False),
            info=info,
            metrics={"contacts": jnp.sum(view.contacts.mask).astype(jnp.float32)},
        )


# ---------------------------------------------------------------------------
# One compiled rollout for the whole sim suite (see conftest.py)

NUM_ENVS = 2
NUM_STEPS = 8
EPISODE_STEPS = 6  # every env truncates at step 6, inside the rollout


class ToyRun:
    """The toy env and one jitted function: reset N envs, then scan `autoreset_step` over T steps."""

    def __init__(self):
        self.env = FingerBoxEnv(episode_steps=EPISODE_STEPS)
        env = self.env

        def rollout(reset_keys, actions, step_keys):
            init = jax.vmap(env.reset)(reset_keys)

            def body(s, xs):
                a, k = xs
                s2, final_obs = jax.vmap(functools.partial(autoreset_step, env))(s, a, k)
                return s2, (s2, final_obs)

            _, (traj, final_obs) = jax.lax.scan(body, init, (actions, step_keys))
            return init, traj, final_obs

        # Compile-bound (a few envs, a few steps): XLA's least effort (tests/xla_effort.py).
        self._rollout = jax.jit(rollout, compiler_options=FAST_COMPILE)

    def keys(self, seed: int = 0):
        k = jax.random.PRNGKey(seed)
        reset_keys = jax.random.split(jax.random.fold_in(k, 1), NUM_ENVS)
        step_keys = jax.random.split(jax.random.fold_in(k, 2), NUM_STEPS * NUM_ENVS).reshape(NUM_STEPS, NUM_ENVS, 2)
        return reset_keys, step_keys

    def actions(self, seed: int = 0):
        return jax.random.uniform(jax.random.PRNGKey(100 + seed), (NUM_STEPS, NUM_ENVS, 2), minval=-1.0, maxval=1.0)

    def run(self, actions, seed: int = 0):
        reset_keys, step_keys = self.keys(seed)
        return self._rollout(reset_keys, jnp.asarray(actions, jnp.float32), step_keys)


