"""A cluster that fails the ways real ones do, each fault a test on one small sweep (2 arms x 2 seeds of
Pendulum): a worker host cut off mid-run while its process goes on, the scheduler SIGKILLed, the driver
stopped by SIGTERM, a full disk under the run folders, torn files.

The cluster tests run Dask's scheduler and workers on hosts of their own (``tests/netns.py``: network
namespaces on a bridge, one address each, as root), the run folders on the machine's file system that
every host sees, as on an NFS cluster; the driver runs on the scheduler's host. Without root or without
``ip`` those tests skip (fail under CI). "Identical" means every CSV column except ``wall_time``, against
the same grid trained on the local backend (asked for at the end, so a test that skips trains none).
Every process a test starts is ended by its PID, and every namespace, veth, bridge and mount removed,
however the test ends. The faults and what to do about each: docs/netns_cluster.md, "When the cluster fails".
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest

from hw4lib import runs, sweep, train
from hw4lib.cli import main
from hw4lib.errors import PROG
from tests.helpers import assert_same_run, dask_scheduler_command, dask_worker_command, folder_bytes, unavailable
from tests.netns import Hosts, listening, why_not
from tests.test_sigterm import TINY_CONFIGS, assert_stopped_at, started as running
from tests.test_sweep import CELLS, DASK, GRID, NO_PROFILER, assert_identical, metadata, wait_for, write_grid

ROOT = Path(__file__).resolve().parents[1]
TOTAL = 1600  # GRID's: 8 episodes of 200 steps, a checkpoint at each end
# for the cut-off worker: long enough that, sent every run at the start, it still trains when the scheduler
# gives up on it (after about 7 s: the check there)
LONG_GRID, LONG_TOTAL = GRID.replace("total_steps = 1600", "total_steps = 2400"), 2400
PORT = 8786  # each host has ports of its own: a new scheduler comes back at the old one's address
# connections: a host that does not answer is given up after 2 s, not 30
DASK_ENV = {**NO_PROFILER, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
LOCAL = ("--workers", "2", "--no-progress")  # a sweep on the local backend


def run_dirs(out: Path) -> list[Path]:
    return [out / arm / f"seed{seed}" for arm, seed in CELLS]


def begun(out: Path) -> list[Path]:
    return [d for d in run_dirs(out) if (d / runs.METADATA).exists()]


def from_steps(run_dir: Path) -> list[int]:
    return [e["from_step"] for e in metadata(run_dir)["ran_on"]]


def assert_trained_once(out: Path, total: int = TOTAL) -> None:
    """Every run complete, each of its stretches begun where the one before stopped: no step trained twice."""
    for run_dir in run_dirs(out):
        assert runs.RunFolder(run_dir).is_complete(total), run_dir
        steps = from_steps(run_dir)
        assert steps[0] == 0 and steps == sorted(set(steps)), f"{run_dir}: stretches from steps {steps}"


@pytest.fixture(scope="module")
def long_local_sweep(tmp_path_factory) -> Path:
    """LONG_GRID trained once on the local backend, uninterrupted (``local_sweep``, conftest.py: GRID's)."""
    folder = tmp_path_factory.mktemp("long-local")
    assert main(["sweep", str(write_grid(folder, LONG_GRID)), "--workers", "2", "--no-progress"]) == 0
    return folder / "out"


# ---- the cluster: a scheduler host and two worker hosts --------------------------------------------------------
class Cluster:
    """Dask on three hosts of their own: ``scheduler`` (the driver runs there too), ``w0`` and ``w1``."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.hosts = Hosts(["scheduler", "w0", "w1"])
        self.address = f"tcp://{self.hosts['scheduler'].address}:{PORT}"
        self.procs: dict[str, tuple[str, subprocess.Popen]] = {}  # by role: the host it runs on, the process
        self.log = folder / "netns_cluster.log"

    def start(self, role: str, host: str, argv: list, log: Path, **kwargs) -> subprocess.Popen:
        self.procs[role] = host, self.hosts.start(host, argv, log, **kwargs)
        return self.procs[role][1]

    def scheduler(self, **env: str) -> subprocess.Popen:
        host = self.hosts["scheduler"].address
        n = sum(name.startswith("scheduler") for name in self.procs)
        proc = self.start(f"scheduler{n}", "scheduler",
                          dask_scheduler_command(DASK, self.folder / f"scheduler{n}.json", host, PORT), self.log,
                          env={**DASK_ENV, **env})
        wait_for(lambda: (self.folder / f"scheduler{n}.json").exists(), 60, "the scheduler", 0.1)
        return proc

    def workers(self, *names: str) -> list[subprocess.Popen]:
        """A worker (and its nanny) on each host of ``names``, all started at once; back once each has registered."""
        before = {name: len(self.registrations(name)) for name in names}
        started = []
        for name in names:
            started.append(self.start(f"{name}.{before[name]}", name, dask_worker_command(
                DASK, self.address, name, self.hosts[name].address), self.log, cwd=ROOT, env=DASK_ENV))
        wait_for(lambda: all(len(self.registrations(n)) > before[n] for n in names), 60, f"workers {names}", 0.1)
        return started

    def registrations(self, name: str) -> list[str]:
        return re.findall(rf"Register worker addr: \S+ name: {name}\b", self.log.read_text()) \
            if self.log.exists() else []

    def driver(self, grid: Path, log: Path) -> subprocess.Popen:
        """``sweep GRID --backend dask`` on the scheduler's host, its output in ``log``."""
        return self.start(f"driver.{log.stem}", "scheduler", [
            sys.executable, "-m", "hw4lib", "sweep", grid, "--backend", "dask", "--scheduler", self.address,
            "--no-progress"], log, cwd=ROOT, env=DASK_ENV)

    def assert_own_listeners(self) -> None:
        """Every listener of every process started here, and every listener in each host's namespace, is on that
        host's own address (or 127.0.0.1): nothing listens on another interface or on all of them."""
        elsewhere = []
        for name, host in self.hosts.hosts.items():
            mine = (host.address, "127.0.0.1")
            elsewhere += [f"{name}: {a}" for a in host.listeners() if a.rsplit(":", 1)[0].strip("[]") not in mine]
            for role, (on, proc) in self.procs.items():
                if on == name and proc.poll() is None:
                    found = listening(proc.pid)  # a scheduler: its comm and HTTP server; a worker: 3 (nanny too)
                    assert len(found) >= (0 if role.startswith("driver") else 2), f"{role}: {found}"
                    elsewhere += [f"{role} (pid {pid}): {h}:{p}" for pid, h, p in found if h not in mine]
        assert not elsewhere, f"listening beyond the hosts' own addresses: {elsewhere}"

    def close(self) -> None:
        self.hosts.close()


@pytest.fixture
def netns_cluster(tmp_path):
    if reason := why_not():
        unavailable(f"{reason}: no hosts of their own for the cluster tests", "iproute2 and runs the tests as root")
    try:
        made = Cluster(tmp_path)
    except subprocess.CalledProcessError as exc:  # root in a container without the right to make namespaces
        unavailable(f"{' '.join(exc.cmd)}: {exc.stderr.strip()}", "iproute2 and runs the tests as root")
    try:
        yield made
    finally:
        made.close()


# ---- a worker host cut off mid-run ------------------------------------------------------------------------------
class TwoAtOnce(threading.Thread):
    """Watches every run's ``ran_on`` (metadata.json) every 20 ms: a stretch begun while the process of an earlier
    stretch of the same run is still alive means two processes trained that run at the same time. With the
    folder lock a run's next stretch begins only once the process before it is gone (or the run is complete, and
    then none begins)."""

    def __init__(self, out: Path):
        super().__init__(daemon=True)
        self.out, self.stop, self.found, self.workers = out, threading.Event(), [], set()

    def run(self) -> None:
        import psutil

        def alive(pid: int) -> bool:
            try:
                return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
            except psutil.NoSuchProcess:
                return False

        seen: dict[Path, list[dict]] = {d: [] for d in run_dirs(self.out)}
        while not self.stop.wait(0.02):
            for run_dir, before in seen.items():
                try:
                    stretches = metadata(run_dir).get("ran_on", [])
                except (OSError, ValueError):
                    continue
                for new in (s for s in stretches if s not in before):
                    self.found += [f"{run_dir.relative_to(self.out)}: {new['worker']} (pid {new['pid']}) began at step "
                                   f"{new['from_step']} while {old['worker']}'s process (pid {old['pid']}), which "
                                   f"began at step {old['from_step']}, still trained it"
                                   for old in before if old["pid"] != new["pid"] and alive(old["pid"])]
                    before.append(new)
                    self.workers.add(new["worker"])


def test_a_worker_host_cut_off_mid_run_never_trains_a_run_at_the_same_time_as_another(netns_cluster, tmp_path, request):
    # the scheduler gives up on a worker that has not been heard from for 5 s (worker-ttl: checked every second,
    # at least 10 heartbeats of 0.5 s); with no queue on the scheduler (saturation inf) w0 is sent every run
    # at once, and goes on training them, one after another, while it is cut off
    netns_cluster.scheduler(DASK_DISTRIBUTED__SCHEDULER__WORKER_TTL="1s",
                      DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION="inf")
    w0, = netns_cluster.workers("w0")
    out = tmp_path / "out"
    driver = netns_cluster.driver(write_grid(tmp_path, LONG_GRID), tmp_path / "driver.log")
    wait_for(lambda: any(metadata(d)["step"] > 0 for d in begun(out)), 120, "w0's first checkpoint")
    netns_cluster.assert_own_listeners()
    watch = TwoAtOnce(out)
    watch.start()
    try:
        netns_cluster.hosts.link("w0", up=False)
        netns_cluster.workers("w1")
        w0_address = re.search(r"Register worker addr: (\S+) name: w0\b", netns_cluster.log.read_text()).group(1)
        wait_for(lambda: f"Remove worker addr: {w0_address} " in netns_cluster.log.read_text(), 120,
                 "the scheduler to give w0 up")
        unfinished = [d for d in run_dirs(out) if not runs.RunFolder(d).is_complete(LONG_TOTAL)]
        netns_cluster.assert_own_listeners()
        # still cut off, w0 goes on with the runs it was sent, and w1 is given them too: the link comes back once
        # w1 has begun one (or, where w0 was on the last one, w1 found them all finished)
        wait_for(lambda: "w1" in watch.workers or driver.poll() is not None, 300, "w1 to begin a run")
        netns_cluster.hosts.link("w0", up=True)  # w0 hears it was given up: it ends the run it trains, then stops
        assert driver.wait(timeout=300) == 0, (tmp_path / "driver.log").read_text()
        w0.wait(timeout=60)
    finally:
        watch.stop.set()
        watch.join()
    assert unfinished, "w0 finished the whole sweep before the scheduler gave it up: nothing was contended"
    assert not watch.found, "\n".join(watch.found)
    assert_trained_once(out, LONG_TOTAL)
    assert_identical(out, request.getfixturevalue("long_local_sweep"))


# ---- the scheduler lost -------------------------------------------------------------------------------------------
def test_scheduler_killed_mid_sweep_then_the_same_command_finishes_every_run_trains_none_twice(netns_cluster, tmp_path,
                                                                                                 request):
    scheduler = netns_cluster.scheduler()
    netns_cluster.workers("w0", "w1")
    out = tmp_path / "out"
    grid = write_grid(tmp_path)
    driver = netns_cluster.driver(grid, tmp_path / "first.log")
    wait_for(lambda: any(runs.RunFolder(d).is_complete(TOTAL) for d in begun(out)), 120, "a first run to finish")
    netns_cluster.assert_own_listeners()
    os.killpg(scheduler.pid, signal.SIGKILL)
    assert driver.wait(timeout=60) == 1
    said = (tmp_path / "first.log").read_text().splitlines()
    assert said[-1:] == [f"error: lost the scheduler at {netns_cluster.address}: run the same command again once a "
                         f"scheduler and its workers are up; finished runs are left as they are, the others continue "
                         f"from their last checkpoints"], said
    # before it, only runs the driver saw finish, each once, and each complete on disk
    finished = {f"{arm.rsplit('/', 1)[-1]} seed {seed}: complete ({d})" for (arm, seed), d in zip(CELLS, run_dirs(out))
                if runs.RunFolder(d).is_complete(TOTAL)}
    assert len(set(said[:-1])) == len(said[:-1]) and set(said[:-1]) <= finished, said
    # its workers end the runs they train and stop (Dask's workers do not outlive their scheduler): new ones
    netns_cluster.scheduler()
    netns_cluster.workers("w0", "w1")
    done = [d for d in begun(out) if runs.RunFolder(d).is_complete(TOTAL)]
    mtimes = {p: p.stat().st_mtime_ns for d in done for p in d.rglob("*")}
    again = netns_cluster.driver(grid, tmp_path / "again.log")
    assert again.wait(timeout=300) == 0, (tmp_path / "again.log").read_text()
    assert {p: p.stat().st_mtime_ns for d in done for p in d.rglob("*")} == mtimes
    assert_trained_once(out)
    assert_identical(out, request.getfixturevalue("local_sweep"))


# ---- the driver stopped -----------------------------------------------------------------------------------------
def test_sigterm_to_the_driver_of_a_cluster_sweep_leaves_metadata_and_status_agreeing(netns_cluster, tmp_path, capsys):
    netns_cluster.scheduler()
    netns_cluster.workers("w0", "w1")
    out = tmp_path / "out"
    grid = write_grid(tmp_path)
    driver = netns_cluster.driver(grid, tmp_path / "driver.log")
    wait_for(lambda: sum(metadata(d)["step"] > 0 for d in begun(out)) == 2, 120, "two runs past a checkpoint")
    netns_cluster.assert_own_listeners()
    driver.send_signal(signal.SIGTERM)  # the driver alone: its workers are on other hosts
    assert driver.wait(timeout=120) == 143, (tmp_path / "driver.log").read_text()
    lines = (tmp_path / "driver.log").read_text().splitlines()
    assert lines[0].startswith("stopping: ") and lines[-1] == "continue with the same command", lines
    assert main(["sweep", str(grid), "--status"]) == 0
    table = {(row.split()[0], int(row.split()[2])): row.split() for row in capsys.readouterr().out.splitlines()[1:]}
    states = []
    for (arm, seed), run_dir in zip(CELLS, run_dirs(out)):
        state, step = table[(arm.rsplit("/", 1)[-1], seed)][3:5] if (run_dir / runs.METADATA).exists() else \
            ("not", "0")
        states.append(state)
        if state == "not":
            assert not run_dir.exists() or not any(run_dir.iterdir()), run_dir
            continue
        step = int(step.replace(",", ""))
        assert (metadata(run_dir)["status"], metadata(run_dir)["step"]) == (state, step), run_dir
        if state == "stopped":
            assert_stopped_at(run_dir, step, step // 200)
            assert f"{arm.rsplit('/', 1)[-1]} seed {seed}: stopped at step {step:,} ({run_dir})" in lines
    assert "stopped" in states, states


# ---- a full disk ---------------------------------------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    """A 6 MiB tmpfs at tmp_path/disk (room for the sweep, not for the sweep and a filler), unmounted at the end."""
    if os.geteuid() != 0:
        unavailable("mounting a small tmpfs needs root: no full disk here", "its packages and runs the tests as root")
    disk = tmp_path / "disk"
    disk.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(disk)], check=True, capture_output=True)
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False, capture_output=True)


def fill(disk: Path) -> Path:
    """Write a file into ``disk`` until it holds no more."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as f:
        for size in (1 << 16, 1 << 12, 1):
            try:
                while True:
                    f.write(b"\0" * size)
            except OSError as exc:
                assert exc.errno == 28, exc
    return filler


def test_a_full_disk_stops_each_run_in_one_line_naming_the_path_and_resume_is_exact(small_disk, request):
    grid = write_grid(small_disk)
    out, log = small_disk / "out", small_disk.parent / "first"
    with running(log, "sweep", grid, *LOCAL) as driver:
        wait_for(lambda: sum(metadata(d)["step"] > 0 for d in begun(out)) == 2, 120, "two runs past a checkpoint")
        filler = fill(small_disk)
        assert driver.wait(timeout=120) == 1
    said = log.with_suffix(".err").read_text()
    assert "Traceback" not in said, said
    errors = [line for line in said.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, said
    for run_dir in begun(out):  # each run that started: named, with its path, and its last checkpoint whole
        assert re.search(rf"NoSpaceError: no space left on the device for {re.escape(str(run_dir))}/\S+; the run "
                         rf"stopped, its last checkpoint kept: free space, then {re.escape(PROG)} resume "
                         rf"{re.escape(str(run_dir))} \(a sweep: the same command again\)(;|$)", errors[0]), errors[0]
        checkpoint = runs.RunFolder(run_dir).load_checkpoint().state.step
        assert checkpoint >= metadata(run_dir)["step"] > 0 and checkpoint % 200 == 0
        assert not list(run_dir.glob(".*.tmp")), list(run_dir.iterdir())
    filler.unlink()
    with running(small_disk.parent / "again", "sweep", grid, *LOCAL) as driver:
        assert driver.wait(timeout=300) == 0, (small_disk.parent / "again.err").read_text()
    assert_trained_once(out)
    assert_identical(out, request.getfixturevalue("local_sweep"))


# ---- torn files ---------------------------------------------------------------------------------------------
def stopped_sweep(grid: Path, at: int) -> None:
    """Every run of ``grid`` trained to the end of the episode after step ``at``, then stopped with a checkpoint,
    as a Ctrl-C leaves it (in this process: a sweep's run is the same run, tests/test_sweep.py)."""
    from hw4lib.training import TrainingStopped, run_to_budget

    for job in sweep.load_sweep(grid).jobs():
        stop = threading.Event()
        job.run_dir.parent.mkdir(parents=True, exist_ok=True)
        with pytest.raises(TrainingStopped):
            run_to_budget(job.agent_config, job.train_config, job.run_dir, stop=stop,
                          progress=lambda step, text: step >= at and stop.set())


def truncate(path: Path, keep: int) -> None:
    with open(path, "r+b") as f:
        f.truncate(keep)


@pytest.mark.slow
def test_torn_checkpoints_and_csvs_are_recovered_or_refused_in_one_line_never_a_silent_restart(local_sweep,
                                                                                              tmp_path, capsys):
    grid = write_grid(tmp_path)
    stopped_sweep(grid, 200)  # stopped at step 400, checkpoint.prev.pt at 200
    out = tmp_path / "out"
    td3_0, td3_1, online_0, online_1 = run_dirs(out)
    ckpt = td3_0 / runs.CHECKPOINT
    truncate(ckpt, ckpt.stat().st_size // 2)  # the newest checkpoint torn: the one before it is used
    episodes, evaluations = td3_1 / runs.EPISODES, td3_1 / runs.EVALUATIONS
    truncate(episodes, episodes.stat().st_size - 5)  # a CSV torn in a row, and one in its header
    truncate(evaluations, 7)
    for name in (runs.CHECKPOINT, runs.PREVIOUS_CHECKPOINT):  # both checkpoints torn: nothing to continue from
        truncate(online_0 / name, (online_0 / name).stat().st_size // 3)
    before = folder_bytes(online_0)
    assert main(["sweep", str(grid), "--status"]) == 0  # read from the torn folders: no traceback
    status = capsys.readouterr().out.splitlines()
    assert len(status) == 5 and all(" stopped " in row for row in status[1:]), status
    with running(tmp_path / "again", "sweep", grid, *LOCAL) as driver:
        assert driver.wait(timeout=300) == 1
    said = (tmp_path / "again.err").read_text()
    assert "Traceback" not in said, said
    assert re.search(rf"^warning: {runs.CHECKPOINT}: unreadable, torn or not a checkpoint \(.+\); using "
                     rf"{runs.PREVIOUS_CHECKPOINT} instead$", said, re.M), said
    errors = [line for line in said.splitlines() if line.startswith("error: ")]
    assert errors == [f"error: td3-online seed 0: RunFolderError: no usable checkpoint in {online_0} "
                      f"({runs.CHECKPOINT}: {errors[0].split(runs.CHECKPOINT + ': ', 1)[1]}"], said
    assert folder_bytes(online_0) == before  # refused: not started over from step 0, nothing written
    for run_dir in (td3_0, td3_1, online_1):  # continued from a checkpoint, each ending as the reference's run
        first, then = from_steps(run_dir)
        assert runs.RunFolder(run_dir).is_complete(TOTAL) and first == 0 < then, (run_dir, from_steps(run_dir))
        assert_same_run(run_dir, local_sweep / run_dir.relative_to(out))
    assert from_steps(td3_0)[1] == from_steps(online_1)[1] - 200  # td3 seed 0 from the checkpoint before the torn one


@pytest.mark.parametrize("name", [runs.METADATA, runs.CONFIG])
def test_a_torn_json_file_of_a_run_is_refused_in_one_line_naming_it(tmp_path, capsys, name):
    """metadata.json and config.json are replaced whole (write, then rename); where a crash tears one anyway (a
    file system whose renames are not atomic) or a hand cuts it, every verb that reads it says so in one line."""
    run_dir = tmp_path / "run"
    train(TINY_CONFIGS[0], replace(TINY_CONFIGS[1], total_steps=400), run_dir, progress=False)
    path = run_dir / name
    truncate(path, path.stat().st_size // 2)
    before = folder_bytes(run_dir)
    verbs = [["resume", run_dir], ["resume", run_dir, "--total-steps", "600"], ["summary", tmp_path]]
    for args in verbs + ([["evaluate", run_dir, "--episodes", "1"]] if name == runs.CONFIG else []):
        assert main([*map(str, args), "--no-progress"] if args[0] == "resume" else list(map(str, args))) == 2, args
        said = capsys.readouterr().err.splitlines()
        assert len(said) == 1 and said[0].startswith(f"error: {path} is not valid JSON ("), (args, said)
        assert said[0].endswith(f"): torn by a crash or cut by hand; put back a whole copy of it, or remove "
                                f"{run_dir} and train it again"), said
    assert folder_bytes(run_dir) == before  # nothing written
