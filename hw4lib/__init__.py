"""hw4lib: DDPG and TD3 on MuJoCo Hopper for Homework 4, from training to the submitted PDF.

Public API::

    from hw4lib import DDPGConfig, TD3Config, TrainConfig, train, resume, load_agent, load_run, load_runs

One way to load each thing: ``load_run(path)`` one run folder, ``load_runs(root)`` every run folder under a
root, ``load_agent(path)`` a trained policy; ``RunFolder`` is what training writes through.
"""

from .agents import DDPG, TD3, make_agent
from .config import DDPGConfig, TD3Config, TrainConfig
from .runs import Run, RunFolder, load_agent, load_run, load_runs
from .rollout import evaluate
from .training import resume, train

__all__ = ["DDPG", "TD3", "DDPGConfig", "TD3Config", "TrainConfig", "Run", "RunFolder", "evaluate", "load_agent",
           "load_run", "load_runs", "make_agent", "resume", "train"]
__version__ = "0.1.0"
