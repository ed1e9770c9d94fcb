"""Residual RL tasks: a policy corrects a reference, guided by the human's contact wrench space.

Two tasks, one training and evaluation code path (`tasks.ResidualTask`):

* the G1 + Dex3 whole body: a residual on the frozen tracker that follows the demo's plan;
* the bimanual Sharpa: a residual on the retargeted wrists and fingers.

Modules (imported on use; this file imports nothing heavy):

* `config` — `SharpaResidualConfig`, `RewardWeights`, the contact-reward variants (pure dataclasses).
* `g1_config` — `G1ResidualConfig`, `G1RewardWeights` (pure dataclasses).
* `reference` — the demo's objects and human contact wrench space on the control grid
  (`ObjectReference`), and the Sharpa reference (plus the retargeted hands).
* `g1_reference` — the demo, its plan (in the demo's world) and its Dex3 fingers on the 50 Hz grid.
* `terms` — what both tasks share: robot support, the contact reward terms, weighted terms, contacts per link.
* `sharpa_task` — `SharpaResidualEnv`; `g1_task` — `G1ResidualEnv`.
* `tasks` — the task protocol, `build_task`, config (de)serialization by robot.
* `curriculum` — `ResidualCurriculum`: the VOC schedule scaled to a run's planned env steps (Sharpa's
  held until the contact reward converges, the G1's fixed as the release's); late-training starts at
  frame 0; the tasks' start curricula.
* `train` — variants x seeds trained side by side in one compiled program; small checkpoints,
  a wall-clock budget, periodic evaluation.
* `evaluate` — evaluation rollouts in MJX or MuJoCo C, rollout files, summaries.
* `metrics` — rollout success, completion ratio, task success (paper sec. 5), ADD-AUC, SP-SR, MP-SR, JPE, RPE, MPPE as pure functions.
"""
