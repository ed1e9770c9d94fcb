"""Residual RL tasks: a policy corrects retargeted references, guided by the human's contact wrench space.

Modules (imported on use; this file imports nothing heavy):

* `config` — `SharpaResidualConfig`, `RewardWeights`, the contact-reward variants (pure dataclasses).
* `reference` — the demo and its retargeted Sharpa hands on the control-rate grid, and the
  human contact wrench space precomputed per frame.
* `sharpa_task` — `SharpaResidualEnv`, the bimanual Sharpa task on `wbm.sim`, and its pure reward kernels.
* `curriculum` — `ResidualCurriculum`: the VOC schedule scaled to a run's planned env steps, held
  until the contact reward converges; late-training starts at frame 0.
* `train` — variants x seeds trained side by side in one compiled program; small checkpoints,
  a wall-clock budget, periodic evaluation.
* `evaluate` — evaluation rollouts in MJX or MuJoCo C, rollout files, summaries.
* `metrics` — rollout success, completion ratio, task success (paper sec. 5), ADD-AUC, SP-SR, MP-SR, JPE, RPE, MPPE as pure functions.
* `commands` — `wbm train residual`, `wbm eval residual`.
"""
