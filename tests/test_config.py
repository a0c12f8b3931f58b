import dataclasses
import math

import pytest

from hw4lib import DDPGConfig, TD3Config, TrainConfig
from hw4lib.config import from_dict, to_dict


@pytest.mark.parametrize("kwargs, message", [
    (dict(gamma=1.0), "gamma must be in \\[0, 1\\)"),
    (dict(gamma=-0.1), "gamma"),
    (dict(tau=0.0), "tau must be in \\(0, 1\\]"),
    (dict(tau=1.5), "tau"),
    (dict(actor_lr=-1e-3), "actor_lr must be a finite number > 0"),
    (dict(critic_lr=math.inf), "critic_lr"),
    (dict(exploration_noise=math.nan), "exploration_noise"),
    (dict(exploration_noise=-0.1), "exploration_noise"),
    (dict(batch_size=0), "batch_size must be a positive integer"),
    (dict(buffer_size=-5), "buffer_size"),
    (dict(hidden_sizes=(64, 0)), "hidden_sizes"),
    (dict(learning_starts=-1), "learning_starts"),
    (dict(behavior_actor="random"), "behavior_actor must be one of target, online"),
])
def test_bad_agent_values_are_refused_with_the_field_named(kwargs, message):
    for cls in (DDPGConfig, TD3Config):
        with pytest.raises(ValueError, match=message):
            cls(**kwargs)


@pytest.mark.parametrize("kwargs", [dict(target_noise=-1.0), dict(noise_clip=math.nan), dict(policy_delay=0)])
def test_bad_td3_values(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        TD3Config(**kwargs)


@pytest.mark.parametrize("kwargs", [dict(total_steps=0), dict(eval_every=0), dict(eval_episodes=-1), dict(env_id="")])
def test_bad_train_values(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        TrainConfig(**kwargs)


def test_td3_extends_ddpg_and_round_trips():
    cfg = TD3Config(hidden_sizes=[8, 4], policy_delay=3)
    assert isinstance(cfg, DDPGConfig) and cfg.hidden_sizes == (8, 4) and cfg.algo == "td3"
    assert from_dict(TD3Config, to_dict(cfg)) == cfg
    with pytest.raises(ValueError, match="unknown DDPGConfig fields: noise_clip, policy_delay, target_noise"):
        from_dict(DDPGConfig, to_dict(cfg))
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'gamma'"):  # frozen
        cfg.gamma = 0.5
