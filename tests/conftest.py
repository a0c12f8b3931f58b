import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `tests.fake_envs:...` env ids import from the repo root
    sys.path.insert(0, str(ROOT))

from tests.helpers import environment, require_tools  # noqa: E402


def pytest_runtest_setup(item):
    """``@pytest.mark.needs("xelatex", ...)``: the commands a test needs, through the one guard (skipped here,
    failed under CI, which installs them)."""
    for mark in item.iter_markers("needs"):
        require_tools(*mark.args, **mark.kwargs)


@pytest.fixture
def tiny_td3():
    """A TD3 agent small enough to update thousands of times in a second or two."""
    from hw4lib import TD3Config, make_agent
    from hw4lib.envs import EnvSpec

    spec = EnvSpec("none", obs_dim=3, act_dim=2, action_low=(-1.0, -2.0), action_high=(1.0, 2.0))
    return make_agent(spec, TD3Config(hidden_sizes=(16, 16), batch_size=8, buffer_size=100), seed=0)


@pytest.fixture(scope="session")
def local_sweep(tmp_path_factory):
    """The grid of tests/test_sweep.py trained once on the local backend, uninterrupted: the reference that the
    sweep tests and the cluster-fault tests (tests/test_faults.py) compare with."""
    from hw4lib.cli import main
    from tests.test_sweep import write_grid

    folder = tmp_path_factory.mktemp("local")
    assert main(["sweep", str(write_grid(folder)), "--workers", "2", "--no-progress"]) == 0
    return folder / "out"


# a tiny fresh training run inside the Hopper notebooks, whatever results/ holds; None: unset for the kernel
SMOKE_ENV = {"HW4_TRAIN_STEPS": "600", "HW4_TRAIN_SEEDS": None, "HW4_RESULTS": None}


@pytest.fixture(scope="session")
def legend_log(tmp_path_factory):
    """The file the notebook kernels' legend probe writes to (tests/legend_probe.py), and their environment."""
    from tests.legend_probe import startup_dir

    folder = tmp_path_factory.mktemp("ipython")
    log = folder / "legends.jsonl"
    return log, startup_dir(folder, log)


@pytest.fixture(scope="session")
def executed_notebooks(tmp_path_factory, legend_log):
    """Every notebook executed once, headless, with the smoke budget: (build dir, {name: (notebook, seconds)}).

    Shared by the notebook tests and the report test, which reuses them with ``execute=False``. Every
    figure they draw has its legend recorded (``legend_log``)."""
    import time

    from hw4lib.report import NOTEBOOKS, execute_notebook

    out_dir = tmp_path_factory.mktemp("report-build")
    notebooks = {}
    with environment({**SMOKE_ENV, **legend_log[1]}):  # the kernels inherit the environment
        for name in NOTEBOOKS:
            start = time.perf_counter()
            nb = execute_notebook(ROOT / "notebooks" / name, out_dir / "executed" / name)
            notebooks[name] = (nb, time.perf_counter() - start)
    return out_dir, notebooks
