"""FlashSAC replay buffers sized from the memory the device offers; a given size that cannot fit stops
before compiling, naming the option.

Device memory is what JAX's allocator may hold: 75 % of the card by default. Measured: 59.4 GiB on an
H100 80GB (2026-12-23). The H200's is taken as 0.75 x 139 GiB (the card's memory as the device tool
reports it), not measured.
"""

import dataclasses
import types

import pytest

from wbm.residual import learners, train
from wbm.residual.config import TERM_NAMES
from wbm.residual.g1_config import G1_TERM_NAMES
from wbm.rl import flashsac

GiB = 2**30
H100 = int(59.4 * GiB)
H200 = int(0.75 * 139 * GiB)
OBS = {"policy": 551, "critic": 602}  # the Sharpa task's observation sizes
ENV = types.SimpleNamespace(action_size=56, reward_terms=TERM_NAMES, robot_name="sharpa_bimanual")
G1_OBS = {"policy": 578, "critic": 599}  # the G1 + Dex3 task's (the release's G1 recipe with the wrist, object-in-hand and contact observations)
G1_ENV = types.SimpleNamespace(action_size=43, reward_terms=G1_TERM_NAMES, robot_name="g1_dex3")


def _sharpa():
    return learners.residual_flashsac_config(2048)  # the recipe: 4,194,304 transitions, fp32 observations


def _g1():
    from wbm.rl.flashsac_config import g1_flashsac_config

    return dataclasses.replace(g1_flashsac_config(), num_envs=2048, replay_obs_dtype="float16")  # 10M, fp16


def test_buffer_bytes_counts_every_leaf():
    cfg = learners.residual_flashsac_config(2, buffer_capacity=2000)
    per_transition = 4 * (2 * (551 + 602) + 56 + 1 + 16) + 2  # obs and next obs, action, base reward, terms; 2 bools
    assert flashsac.buffer_bytes(cfg, OBS, 56, 16) == 2000 * per_transition + 8  # + ptr and size


def _sized(monkeypatch, device_bytes, cfg, obs, env, runs):
    monkeypatch.setattr(train, "device_memory_bytes", lambda device=None: device_bytes)
    sized, line = train.size_replay_to_device(cfg, obs, env, runs)
    need = runs * flashsac.buffer_bytes(sized, obs, env.action_size, len(env.reward_terms))
    more = dataclasses.replace(sized, buffer_capacity=sized.buffer_capacity + cfg.num_envs)
    return sized.buffer_capacity, need, runs * flashsac.buffer_bytes(more, obs, env.action_size, len(env.reward_terms)), line


@pytest.mark.parametrize(
    "device, capacity",
    # One step of 2,048 envs: 2,048 x (4 x (2 x (551 + 602) + 56 + 1 + 15) + 2) = 19,484,672 B. H100: 0.6 x 59.4 GiB / 3
    # = 654.7 steps (the GPU run's "at most 1,341,195 per run fit", in whole steps); H200: 0.6 x 104.25 GiB / 3 = 1,149.0.
    [(H100, 654 * 2048), (H200, 1148 * 2048)],
)
def test_three_sharpa_buffers_take_60_percent_of_the_device(monkeypatch, device, capacity):
    got, need, more, line = _sized(monkeypatch, device, _sharpa(), OBS, ENV, 3)
    assert got == capacity
    assert need <= 0.6 * device < more  # the largest multiple of the 2,048 envs under 60 %
    assert f"{capacity:,} transitions per run" in line and "what fits" in line
    train._check_replay_fits(dataclasses.replace(_sharpa(), buffer_capacity=got), OBS, ENV, 3)  # what auto picks fits


# One step: 2,048 x (2 x 2 x (578 + 599) + 4 x (43 + 1 + 17) + 2) = 10,145,792 B (17 reward terms since the object
# orientation term; the H100 run's 2 x 2,189,312 had 16). H100: 0.34 x 59.4 GiB / 2 = 1,068.7 steps; H200: 0.34 x
# 104.25 GiB / 2 = 1,875.6.
@pytest.mark.parametrize("device, capacity", [(H100, 1068 * 2048), (H200, 1875 * 2048)])
def test_two_g1_fp16_buffers_take_34_percent_of_the_device(monkeypatch, device, capacity):
    got, need, more, line = _sized(monkeypatch, device, _g1(), G1_OBS, G1_ENV, 2)
    assert got == capacity and need <= 0.34 * device < more
    if device == H100:
        assert got < 2_400_000  # 2 x 2.4M ran on the H100, 2 x 3M did not


def test_auto_takes_the_recipe_where_it_fits(monkeypatch):
    got, need, _, line = _sized(monkeypatch, 2**40, _sharpa(), OBS, ENV, 3)
    assert got == 4_194_304 and "the recipe" in line
    got, _, _, _ = _sized(monkeypatch, 2**40, _g1(), G1_OBS, G1_ENV, 2)
    assert got == 10_000_000 // 2048 * 2048


def test_auto_on_a_device_too_small_for_any_buffer_fails_naming_the_option(monkeypatch):
    monkeypatch.setattr(train, "device_memory_bytes", lambda device=None: GiB // 10)  # 1.1 steps
    with pytest.raises(ValueError, match=r"--replay-to-device: .* under n_step \+ 1 = 4 steps of 2,048 envs"):
        train.size_replay_to_device(_sharpa(), OBS, ENV, 3)


def test_buffers_over_the_device_memory_fail_with_what_fits(monkeypatch):
    monkeypatch.setattr(train, "device_memory_bytes", lambda device=None: H100)
    with pytest.raises(ValueError, match=r"--flashsac.buffer-capacity 1,500,000: 3 replay buffer\(s\) need 39\.8 GiB.*at most 1,339,392 transitions per run fit.*--replay-to-device"):
        train._check_replay_fits(learners.residual_flashsac_config(2048, buffer_capacity=1_500_000), OBS, ENV, 3)
    train._check_replay_fits(learners.residual_flashsac_config(2048, buffer_capacity=1_300_000), OBS, ENV, 3)  # the GPU run's
    train._check_replay_fits(learners.residual_ppo_config(2048), OBS, ENV, 3)  # PPO keeps no buffer


def test_a_run_sizes_its_buffers_to_the_device_only_when_asked(monkeypatch):
    """`RunConfig.replay_to_device` (`--replay-to-device`, the default): what `train_variants` applies first."""
    from residual_data import BOX_LIFT

    from wbm.residual.config import sharpa_residual_config

    monkeypatch.setattr(train, "device_memory_bytes", lambda device=None: H100)
    run = train.RunConfig(
        task=sharpa_residual_config(str(BOX_LIFT)), learner=_sharpa(), variants=train.variant_grid(["cws", "position", "none"], [0]),
        out="unused", max_minutes=1.0, replay_to_device=True,
    )
    sized, line = train.replay_sized_run(run, OBS, ENV)
    assert sized.learner.buffer_capacity == 654 * 2048 and line.startswith("replay buffer: 1,339,392 transitions per run")
    assert dataclasses.replace(sized, learner=run.learner) == run  # nothing else changes
    fixed = dataclasses.replace(run, replay_to_device=False)
    assert train.replay_sized_run(fixed, OBS, ENV) == (fixed, None)  # a given number stays (and _check_replay_fits judges it)
    ppo = dataclasses.replace(run, learner=learners.residual_ppo_config(2048))
    assert train.replay_sized_run(ppo, OBS, ENV) == (ppo, None)
