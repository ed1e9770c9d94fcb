"""A FlashSAC run whose replay buffers cannot fit the device stops before compiling, naming the option."""

import types

import pytest

from wbm.residual import train
from wbm.rl import flashsac

OBS = {"policy": 551, "critic": 602}  # the Sharpa task's observation sizes
ENV = types.SimpleNamespace(action_size=56, reward_terms=tuple(f"t{i}" for i in range(16)))


def test_buffer_bytes_counts_every_leaf():
    cfg = train.residual_flashsac_config(2, buffer_capacity=2000)
    per_transition = 4 * (2 * (551 + 602) + 56 + 1 + 16) + 2  # obs and next obs, action, base reward, terms; 2 bools
    assert flashsac.buffer_bytes(cfg, OBS, 56, 16) == 2000 * per_transition + 8  # + ptr and size


def test_buffers_over_the_device_memory_fail_with_what_fits(monkeypatch):
    monkeypatch.setattr(flashsac, "device_memory_bytes", lambda device=None: 80 * 2**30)
    recipe = train.residual_flashsac_config(2048)  # 4.19M transitions: 37 GiB per run
    with pytest.raises(ValueError, match=r"--flashsac.buffer-capacity 4,194,304: 3 replay buffer\(s\) need 111\.\d GiB.*at most 1,80\d,\d\d\d transitions per run fit"):
        train._check_replay_fits(recipe, OBS, ENV, 3)
    train._check_replay_fits(train.residual_flashsac_config(2048, buffer_capacity=1_500_000), OBS, ENV, 3)
    train._check_replay_fits(train.residual_ppo_config(2048), OBS, ENV, 3)  # PPO keeps no buffer
