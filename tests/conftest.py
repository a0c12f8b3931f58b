import sys
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `tests.fake_envs:...` env ids import from the repo root
    sys.path.insert(0, str(ROOT))

from tests.helpers import environment, execute_notebook, require_tools  # noqa: E402


# the fixtures that execute notebooks, make hosts of their own or mount a disk, and drive a browser: a test that
# takes one is marked so (``make check`` runs the tests with none of these marks, nor ``slow``)
MARKED_BY_FIXTURE = {"notebook": {"executed_notebooks", "notebook_01", "reference_notebooks", "mixed_notebooks",
                                  "legend_log", "smoke", "web_page"},
                     "root": {"netns_cluster", "small_disk"}, "browser": {"browser"}}


def pytest_collection_modifyitems(items):
    for item in items:
        for mark, fixtures in MARKED_BY_FIXTURE.items():
            if fixtures & set(item.fixturenames):
                item.add_marker(mark)


# the test files that read the session's smoke notebooks (``executed_notebooks``): one unit of work for
# pytest-xdist, so that one worker executes them (each worker that ran one of these files would execute them again)
SMOKE_NOTEBOOK_FILES = {"test_figures.py", "test_html_report.py", "test_notebooks_hopper.py", "test_report.py",
                        "test_seams.py"}


@pytest.hookimpl(optionalhook=True)  # pytest-xdist's hook: without xdist, never called
def pytest_xdist_make_scheduler(config, log):
    """`--dist loadfile` (each file's tests in one worker, one after another), with SMOKE_NOTEBOOK_FILES one unit."""
    if config.getoption("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class Scheduling(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            path = super()._split_scope(nodeid)
            return "the smoke notebooks' files" if Path(path).name in SMOKE_NOTEBOOK_FILES else path

    return Scheduling(config, log)


def pytest_runtest_setup(item):
    """``@pytest.mark.needs("xelatex", ...)``: the commands a test needs, through the one guard (skipped here,
    failed under CI, which installs them)."""
    for mark in item.iter_markers("needs"):
        require_tools(*mark.args, **mark.kwargs)


@pytest.fixture(scope="session", autouse=True)
def session_build(tmp_path_factory):
    """The session fixtures' build folder (``HW4_BUILD``), set before any of them runs: nothing the suite does
    writes into the checkout's build/."""
    with environment({"HW4_BUILD": str(tmp_path_factory.mktemp("session-build"))}):
        yield


@pytest.fixture(autouse=True)
def own_build(tmp_path_factory, monkeypatch):
    """Each test's own build folder (``HW4_BUILD``: what a notebook trains and films goes there), never the
    checkout's build/: no test reads what another left, whatever their order."""
    monkeypatch.setenv("HW4_BUILD", str(tmp_path_factory.mktemp("build")))


@pytest.fixture
def tiny_td3():
    """A TD3 agent small enough to update thousands of times in a second or two."""
    from hw4lib import TD3Config, make_agent
    from hw4lib.envs import EnvSpec

    spec = EnvSpec("none", obs_dim=3, act_dim=2, action_low=(-1.0, -2.0), action_high=(1.0, 2.0))
    return make_agent(spec, TD3Config(hidden_sizes=(16, 16), batch_size=8, buffer_size=100), seed=0)


@pytest.fixture(scope="session")
def straight(tmp_path_factory):
    """tests/kill_driver.py's run trained without a stop, once for the suite: the reference that a run killed
    and resumed must equal (test_reliability, test_seams)."""
    from tests.helpers import trained_straight

    return trained_straight(tmp_path_factory, "straight")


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
# DDPG's smoke budget is two seeds (the notebooks' several-seed path, a sweep); TD3's one, beside both of them
SMOKE_SEEDS = {"02_ddpg_hopper.ipynb": "2"}


@pytest.fixture(scope="session")
def legend_log(tmp_path_factory):
    """The file the notebook kernels' legend probe writes to (tests/legend_probe.py), and their environment."""
    from tests.legend_probe import startup_dir

    folder = tmp_path_factory.mktemp("ipython")
    log = folder / "legends.jsonl"
    return log, startup_dir(folder, log)


@pytest.fixture(scope="session")
def notebook_01(tmp_path_factory, legend_log):
    """Problem 1's notebook executed once, headless (it reads no runs, so every build shares it): (its build dir,
    notebook, seconds). Its figures' legends are recorded (``legend_log``)."""
    from hw4lib.report import NOTEBOOKS

    out_dir = tmp_path_factory.mktemp("notebook-01")
    return (out_dir, *execute_notebook(NOTEBOOKS[0], out_dir, {**legend_log[1], "HW4_BUILD": str(out_dir)}))


@pytest.fixture(scope="session")
def executed_notebooks(tmp_path_factory, legend_log, notebook_01):
    """Every notebook executed once, headless, with the smoke budget: (build dir, {name: (notebook, seconds)}).

    Shared by the notebook tests and the report test, which reuses them with ``execute=False``. Every
    figure they draw has its legend recorded (``legend_log``)."""
    import shutil

    from hw4lib.report import NOTEBOOKS

    out_dir = tmp_path_factory.mktemp("report-build")
    (out_dir / "executed").mkdir()
    shutil.copyfile(notebook_01[0] / "executed" / NOTEBOOKS[0], out_dir / "executed" / NOTEBOOKS[0])
    notebooks = {NOTEBOOKS[0]: notebook_01[1:]}
    for name in NOTEBOOKS[1:]:
        environ = {**SMOKE_ENV, **legend_log[1], "HW4_BUILD": str(out_dir), "HW4_TRAIN_SEEDS": SMOKE_SEEDS.get(name)}
        notebooks[name] = execute_notebook(name, out_dir, environ)
    return out_dir, notebooks


# the committed reference runs, as `make report` shows them: no training, results/, Hopper-v5
REFERENCE_ENV = {"HW4_TRAIN_STEPS": None, "HW4_TRAIN_SEEDS": None, "HW4_LEARNING_STARTS": None,
                 "HW4_RESULTS": None, "HW4_ENV": None}


@pytest.fixture(scope="session")
def reference_notebooks(tmp_path_factory):
    """The Hopper notebooks (02, 03) executed once, headless, on results/: the cells the reference PDF's 2.2 and
    2.3 are made of. {name: notebook}."""
    from hw4lib.report import NOTEBOOKS

    out_dir = tmp_path_factory.mktemp("reference-build")
    environ = {**REFERENCE_ENV, "HW4_BUILD": str(out_dir)}
    return {name: execute_notebook(name, out_dir, environ)[0] for name in NOTEBOOKS[1:]}


class SummaryRun(NamedTuple):
    """One `summary results` of the session: what it printed, the legends of the figures it drew, and
    ``git status --porcelain results`` before and after it."""

    code: int
    out: str
    legends: list
    status_before: str
    status_after: str
    folder: Path   # its working directory: the figures are under build/summary/ there


@pytest.fixture(scope="session")
def summary_results(tmp_path_factory) -> SummaryRun:
    """`summary results --at-step 300000 --versus td3:ddpg td3-online:sb3-td3`, run once for the suite (in this
    process, from a folder of its own, to the default figure path), every figure's legend recorded
    (tests/legend_probe.py)."""
    import contextlib
    import io
    import subprocess

    from matplotlib.backend_bases import FigureCanvasBase

    from hw4lib import cli
    from tests import legend_probe

    def status() -> str:
        return subprocess.run(["git", "status", "--porcelain", "results"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout

    folder, before, out = tmp_path_factory.mktemp("summary"), status(), io.StringIO()
    log = folder / "legends.jsonl"
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(out):
        mp.chdir(folder)
        mp.setattr(FigureCanvasBase, "print_figure", legend_probe.wrap(FigureCanvasBase.print_figure, log))
        code = cli.main(["summary", str(ROOT / "results"), "--at-step", "300000", "--versus", "td3:ddpg",
                         "td3-online:sb3-td3"])
    return SummaryRun(code, out.getvalue(), legend_probe.read(log), before, status(), folder)
