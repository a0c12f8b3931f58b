import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `tests.fake_envs:...` env ids import from the repo root
    sys.path.insert(0, str(ROOT))


@pytest.fixture
def tiny_td3():
    """A TD3 agent small enough to update thousands of times in a second or two."""
    from hw4lib import TD3Config, make_agent
    from hw4lib.envs import EnvSpec

    spec = EnvSpec("none", obs_dim=3, act_dim=2, action_low=(-1.0, -2.0), action_high=(1.0, 2.0))
    return make_agent(spec, TD3Config(hidden_sizes=(16, 16), batch_size=8, buffer_size=100), seed=0)
