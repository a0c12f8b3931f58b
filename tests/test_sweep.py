"""Sweeps on Dask: the grid file, a real scheduler and workers on 127.0.0.1, a killed worker, a killed driver.

"Identical" below means every CSV column except ``wall_time``. Every process a test starts is
ended by its PID (its whole process group) when the test ends, pass or fail.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hw4lib import grouping, runs, sweep
from hw4lib.cli import main
from tests.helpers import assert_same_run, dask_scheduler_command, dask_worker_command, folder_bytes, stop_group

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / "dask"
NO_PROFILER = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}

# 2 arms x 2 seeds, a few seconds each; a checkpoint at every episode end (Pendulum: 200 steps)
GRID = """\
env = "Pendulum-v1"
total_steps = 1600
seeds = [0, 1]
root = "out"

[train]
checkpoint_every = 200
eval_every = 400
eval_episodes = 1

[arms.td3]
algo = "td3"
overrides = { hidden_sizes = [16, 16], batch_size = 16, learning_starts = 100, behavior_actor = "target" }

[arms.td3-online]
algo = "td3"
folder = "ablations/td3-online"
overrides = { hidden_sizes = [16, 16], batch_size = 16, learning_starts = 100, behavior_actor = "online" }
paired_with = "td3"
"""
CELLS = [("td3", 0), ("td3", 1), ("ablations/td3-online", 0), ("ablations/td3-online", 1)]


def written(folder: Path) -> list[str]:
    """Every path under ``folder``, folders too (``folder_bytes`` sees files only), relative to it."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


def write_grid(folder: Path, text: str = GRID) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "grid.toml"
    path.write_text(text)
    return path


def assert_identical(root: Path, reference: Path) -> None:
    """Every cell of the grid under ``root`` is the reference's run: its CSVs (but wall time) and final weights."""
    for arm, seed in CELLS:
        assert_same_run(root / arm / f"seed{seed}", reference / arm / f"seed{seed}")


def metadata(run_dir: Path) -> dict:
    return json.loads((run_dir / runs.METADATA).read_text())


def wait_for(condition, timeout: float, what: str, poll: float = 0.05):
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(poll)


def free(folder: Path) -> bool:
    return not runs.RunFolder(folder).is_locked()


def listening(pid: int) -> list[tuple[int, str, int]]:
    """(pid, host, port) of every TCP socket, IPv4 or IPv6, listening in process ``pid`` or its descendants."""
    import psutil

    root = psutil.Process(pid)
    found = []
    for proc in (root, *root.children(recursive=True)):
        try:
            found += [(proc.pid, c.laddr.ip, c.laddr.port) for c in proc.net_connections(kind="tcp")
                      if c.status == psutil.CONN_LISTEN]
        except psutil.NoSuchProcess:  # a child that has just exited listens nowhere
            pass
    return found


# ---- the grid file ------------------------------------------------------------
BAD_FILES = {
    "not toml": ("env = Pendulum-v1\n", "is not valid TOML"),
    "unknown field": (GRID.replace("seeds = [0, 1]", "seeds = [0, 1]\nworkers = 2"), "'workers' is not a known field"),
    "bad value": (GRID.replace("total_steps = 1600", "total_steps = -5"), "total_steps must be a positive integer"),
    "unknown override": (GRID.replace("batch_size = 16,", "batch_sise = 16,", 1), "'batch_sise' is not a TD3Config"),
    "bad override": (GRID.replace("batch_size = 16,", "batch_size = 0,", 1), "batch_size must be a positive integer"),
    "duplicate seeds": (GRID.replace("seeds = [0, 1]", "seeds = [0, 1, 1]"), "'seeds' has duplicates: [1]"),
    "empty seeds": (GRID.replace("seeds = [0, 1]", "seeds = []"), "'seeds' must be a non-empty list"),
    "unknown train field": (GRID.replace("eval_episodes = 1", "eval_episodez = 1"), "'eval_episodez' is not a Train"),
    "unknown algo": (GRID.replace('algo = "td3"', 'algo = "sac"', 1), "algo must be one of ddpg, td3"),
    "same folder": (GRID.replace('folder = "ablations/td3-online"', 'folder = "td3"'), "train into the same folder"),
    "paired with nothing": (GRID.replace('paired_with = "td3"', 'paired_with = "td4"'),
                            "paired_with = 'td4' names no other td3 arm of this grid"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_sweep_file_is_one_line_exit_2_nothing_written(tmp_path, capsys, case):
    text, message = BAD_FILES[case]
    path = write_grid(tmp_path, text)
    before = folder_bytes(tmp_path)
    assert main(["sweep", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert written(tmp_path) == ["grid.toml"] and folder_bytes(tmp_path) == before


def test_missing_sweep_file_and_unknown_cell(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "nope.toml")]) == 2
    assert capsys.readouterr().err == f"error: sweep file {tmp_path / 'nope.toml'} does not exist\n"
    path = write_grid(tmp_path)
    before = folder_bytes(tmp_path)
    assert main(["sweep", str(path), "--only", "td3:7"]) == 2
    assert "--only td3:7: no such run in the grid" in capsys.readouterr().err
    assert written(tmp_path) == ["grid.toml"] and folder_bytes(tmp_path) == before


@pytest.mark.slow
def test_dead_scheduler_address_is_reported_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT_S", 1)  # not the 10 s a real address is given
    with socket.socket() as s:  # a port on loopback where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    dead = f"tcp://127.0.0.1:{port}"
    path = write_grid(tmp_path)
    before = folder_bytes(tmp_path)
    assert main(["sweep", str(path), "--backend", "dask", "--scheduler", dead]) == 2
    err = capsys.readouterr().err
    assert f"no Dask scheduler answered at tcp://127.0.0.1:{port} within 1 s" in err and err.count("\n") == 1
    assert written(tmp_path) == ["grid.toml"] and folder_bytes(tmp_path) == before


# ---- the local backend ------------------------------------------------------------
def test_local_sweep_trains_the_grid_keeps_it_and_reports_status(local_sweep, capsys):
    for arm, seed in CELLS:
        run = runs.load_run(local_sweep / arm / f"seed{seed}")
        assert run.metadata["status"] == "complete" and run.train_config.seed == seed
        assert run.agent_config.behavior_actor == ("online" if "online" in arm else "target")
        assert run.metadata["ran_on"][0]["from_step"] == 0 and run.metadata["ran_on"][0]["host"]
    for arm in ("td3", "ablations/td3-online"):  # the grid is kept with its results
        assert (local_sweep / arm / "sweep-grid.toml").read_text() == GRID
    # --status reads the folders alone: no scheduler, nothing written
    before = {p: p.stat().st_mtime_ns for p in local_sweep.rglob("*")}
    assert main(["sweep", str(local_sweep.parent / "grid.toml"), "--status"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5 and all(" complete " in line and "1,600" in line for line in lines[1:])
    assert [line.split()[:2] for line in lines[1:3]] == [["td3", "-"], ["td3-online", "td3"]]  # the one pairing
    assert {p: p.stat().st_mtime_ns for p in local_sweep.rglob("*")} == before


@pytest.mark.slow
def test_sweep_runs_are_identical_to_train_alone(local_sweep, tmp_path):
    from hw4lib import TD3Config, TrainConfig, train

    for seed in (1,):
        train(TD3Config(hidden_sizes=(16, 16), batch_size=16, learning_starts=100, behavior_actor="target"),
              TrainConfig(env_id="Pendulum-v1", total_steps=1600, seed=seed, checkpoint_every=200, eval_every=400,
                          eval_episodes=1), tmp_path / f"seed{seed}", progress=False)
        assert_same_run(tmp_path / f"seed{seed}", local_sweep / "td3" / f"seed{seed}")


@pytest.mark.slow
def test_a_folder_held_by_another_process_is_waited_for_in_one_line(tmp_path, capsys):
    path = write_grid(tmp_path, GRID.replace("seeds = [0, 1]", "seeds = [0]"))
    held, release = threading.Event(), threading.Event()

    def orphan() -> None:  # stands in for a run of an earlier sweep that still trains the folder
        with runs.RunFolder(tmp_path / "out" / "td3" / "seed0").lock():
            held.set()
            release.wait(60)

    holder = threading.Thread(target=orphan)
    holder.start()
    held.wait(10)
    threading.Timer(6.0, release.set).start()  # the driver asks at once
    try:
        assert main(["sweep", str(path), "--only", "td3", "--no-progress"]) == 0
    finally:
        release.set()
        holder.join()
    err = capsys.readouterr().err
    waiting = [line for line in err.splitlines() if "being trained by another process" in line]
    assert len(waiting) == 1 and waiting[0].startswith("td3 seed 0: ") and "waiting for it" in waiting[0]
    assert metadata(tmp_path / "out" / "td3" / "seed0")["status"] == "complete"


def test_a_worker_that_cannot_see_the_results_root_fails_naming_the_path(tmp_path):
    job = sweep.load_sweep(write_grid(tmp_path)).jobs()[0]  # its arm folder was never made on this "machine"
    before = folder_bytes(tmp_path)
    with pytest.raises(sweep.SweepError, match=f"cannot see {job.run_dir.parent}: the results root must be"):
        sweep.run_job(job)
    assert written(tmp_path) == ["grid.toml"] and folder_bytes(tmp_path) == before


@pytest.mark.slow
def test_driver_killed_then_the_same_command_finishes_untouched_and_identical(local_sweep, tmp_path):
    path = write_grid(tmp_path)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hw4lib", "sweep", str(path), "--workers", "2", "--no-progress"]
    with open(tmp_path / "driver.log", "w") as log:  # a file, not a pipe: a stray worker could hold a pipe open
        driver = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        # finished: final weights and the closing checkpoint written (a kill between the two leaves a run to resume)
        finished = wait_for(lambda: [c for c in CELLS
                                     if runs.RunFolder(out / c[0] / f"seed{c[1]}").is_complete(1600)], 300,
                            "a first run to finish")
        driver.kill()  # SIGKILL: no clean-up of any kind
        driver.wait(timeout=30)
        # the LocalCluster's workers die with their parent: every folder comes free
        wait_for(lambda: all(free(out / a / f"seed{s}") for a, s in CELLS if (out / a / f"seed{s}").exists()), 60,
                 "the killed driver's workers to stop")
        done = [out / a / f"seed{s}" for a, s in finished]
        mtimes = {p: p.stat().st_mtime_ns for d in done for p in d.iterdir()}
        again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, start_new_session=True)
        assert again.returncode == 0, again.stderr
        assert {p: p.stat().st_mtime_ns for d in done for p in d.iterdir()} == mtimes
        assert_identical(out, local_sweep)
    finally:
        stop_group(driver)


# ---- a real cluster: `dask scheduler` and two `dask worker` processes on 127.0.0.1 -------------------------
@pytest.fixture
def cluster(tmp_path):
    """A scheduler and workers w0, w1, each its own process group, every listener on loopback; all of them
    killed at the end."""
    address_file = tmp_path / "scheduler.json"
    procs = {}
    logs = open(tmp_path / "cluster.log", "w")
    try:
        procs["scheduler"] = subprocess.Popen(dask_scheduler_command(DASK, address_file), stdout=logs,
                                              stderr=subprocess.STDOUT, start_new_session=True, env=NO_PROFILER)
        wait_for(lambda: address_file.exists() and address_file.read_text().strip(), 60, "the scheduler", 0.2)
        address = json.loads(address_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("w0", "w1"):
            procs[name] = subprocess.Popen(dask_worker_command(DASK, address, name), cwd=ROOT, stdout=logs,
                                           stderr=subprocess.STDOUT, start_new_session=True, env=NO_PROFILER)
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address, procs
    finally:
        for proc in procs.values():
            stop_group(proc)
        logs.close()


def test_every_listener_of_the_cluster_is_on_loopback(cluster):
    address, procs = cluster
    sockets = {name: listening(proc.pid) for name, proc in procs.items()}
    # the scheduler: its comm and its HTTP server; a worker: its nanny, the worker and the worker's HTTP server
    assert {name: len(found) for name, found in sockets.items()} == {"scheduler": 2, "w0": 3, "w1": 3}, sockets
    assert ("127.0.0.1", int(address.rsplit(":", 1)[1])) in [(host, port) for _, host, port in sockets["scheduler"]]
    elsewhere = {name: [f"{host}:{port} (pid {pid})" for pid, host, port in found if host != "127.0.0.1"]
                 for name, found in sockets.items()}
    assert not any(elsewhere.values()), f"listening beyond 127.0.0.1: {elsewhere}"


@pytest.mark.slow
def test_the_local_backend_listens_on_loopback_only():
    import psutil

    with sweep.connect("local", None, 2) as client:
        client.wait_for_workers(2, timeout=60)
        found = listening(psutil.Process().pid)  # this process holds the scheduler and the nannies
    # the scheduler's comm and HTTP server and two nannies here, two workers and their HTTP servers in children
    assert len(found) >= 8, found
    assert [f"{host}:{port} (pid {pid})" for pid, host, port in found if host != "127.0.0.1"] == []


@pytest.mark.slow
def test_real_cluster_finishes_the_sweep_after_a_worker_is_killed(cluster, local_sweep, tmp_path):
    import psutil

    address, procs = cluster
    path = write_grid(tmp_path)
    out = tmp_path / "out"
    with open(tmp_path / "driver.log", "w") as log:
        driver = subprocess.Popen([sys.executable, "-m", "hw4lib", "sweep", str(path), "--backend", "dask",
                                   "--scheduler", address, "--no-progress"], cwd=ROOT, stdout=log,
                                  stderr=subprocess.STDOUT, start_new_session=True)
    try:
        def checkpointed():  # a run past its first checkpoint and still training
            for arm, seed in CELLS:
                run_dir = out / arm / f"seed{seed}"
                if (run_dir / runs.CHECKPOINT).exists() and not (run_dir / runs.FINAL).exists():
                    meta = metadata(run_dir)
                    if meta["step"] > 0:
                        return run_dir, meta
            return None

        run_dir, meta = wait_for(checkpointed, 300, "a run with a checkpoint")
        victim = meta["ran_on"][-1]
        assert victim["worker"] in ("w0", "w1")
        nanny = procs[victim["worker"]]
        assert victim["pid"] in [c.pid for c in psutil.Process(nanny.pid).children(recursive=True)]
        for pid in (nanny.pid, victim["pid"]):  # the worker's processes, by PID
            os.kill(pid, signal.SIGKILL)
        assert driver.wait(timeout=600) == 0, (tmp_path / "driver.log").read_text()
    finally:
        stop_group(driver)
    killed = metadata(run_dir)["ran_on"]
    assert len(killed) >= 2 and killed[-1]["worker"] != victim["worker"] and killed[-1]["from_step"] > 0
    workers = {e["worker"] for a, s in CELLS for e in metadata(out / a / f"seed{s}")["ran_on"]}
    assert workers == {"w0", "w1"}  # both workers ran work
    assert_identical(out, local_sweep)


# ---- devices ---------------------------------------------------------------------
def test_a_run_resumes_only_on_the_device_type_it_started_on(local_sweep, tmp_path, capsys):
    run_dir = tmp_path / "run"
    shutil.copytree(local_sweep / "td3" / "seed0", run_dir)
    shutil.copy(local_sweep / "td3" / "seed0" / runs.PREVIOUS_CHECKPOINT, run_dir / runs.CHECKPOINT)
    meta = metadata(run_dir)
    meta["ran_on"][0]["device"] = "NVIDIA H100 80GB HBM3"  # as if it had started on a GPU
    runs.write_json(run_dir / runs.METADATA, meta)
    before = folder_bytes(run_dir)
    assert main(["resume", str(run_dir), "--total-steps", "2000", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "started on NVIDIA H100 80GB HBM3 and would continue on cpu" in err and err.count("\n") == 1
    after = folder_bytes(run_dir)
    assert set(after) == set(before)


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="no CUDA device on this machine")
def test_cuda_run_trains_records_its_card_and_refuses_to_resume_on_cpu(tmp_path):
    from hw4lib import TD3Config, TrainConfig, train
    from hw4lib.training import resume

    run = train(TD3Config(hidden_sizes=(16, 16), batch_size=16, learning_starts=100),
                TrainConfig(env_id="Pendulum-v1", total_steps=600, checkpoint_every=200, eval_every=300,
                            eval_episodes=1, device="cuda"), tmp_path / "run", progress=False)
    assert run.metadata["ran_on"][0]["device"] != "cpu" and len(run.evaluations["step"]) == 2
    config = json.loads((tmp_path / "run" / runs.CONFIG).read_text())
    config["train"]["device"] = "cpu"
    runs.write_json(tmp_path / "run" / runs.CONFIG, config)
    with pytest.raises(runs.RunFolderError, match="resumes only on the device type it started on"):
        resume(tmp_path / "run", total_steps=800, progress=False)


def test_summary_of_a_sweep_folder_pairs_its_arms_by_the_grid_kept_in_them(local_sweep, tmp_path, capsys):
    from hw4lib import analysis, tables

    grid = (GRID.replace("[arms.td3]", "[arms.reference]").replace("[arms.td3-online]", "[arms.online]")
            .replace('folder = "ablations/td3-online"\n', "")
            .replace('paired_with = "td3"', 'paired_with = "reference"'))
    moved = tmp_path / "elsewhere" / "grid-out"  # another root, other arm names: only the kept grid tells
    for source, arm in (("td3", "reference"), ("ablations/td3-online", "online")):
        shutil.copytree(local_sweep / source, moved / arm, ignore=shutil.ignore_patterns("sweep-*", "*.pt"))
        (moved / arm / "sweep-grid.toml").write_text(grid)
    assert main(["summary", str(moved), "--figure", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    expected = grouping.ablations(runs.load_runs(local_sweep / "td3"), [local_sweep / "ablations" / "td3-online"])[0]
    assert expected.name == "td3-online"
    rows = [line for line in str(tables.ablation_table(expected)).splitlines()
            if line.startswith(("| 0 |", "| 1 |", "| mean"))]
    assert len(rows) == 3 and all(row in out for row in rows)  # the same pairs, found through the kept grid
    assert "### reference (2 seeds, at step " in out and "Ablation online" in out and "| online over reference |" in out
    assert main(["summary", str(tmp_path / "elsewhere" / "nothing")]) == 2
    assert "no run folders under" in capsys.readouterr().err


def test_a_run_killed_while_starting_is_started_again_but_a_foreign_folder_is_refused(tmp_path):
    from hw4lib import TD3Config, TrainConfig
    from hw4lib.training import run_to_budget

    agent = TD3Config(hidden_sizes=(16, 16), batch_size=16, learning_starts=100)
    cfg = TrainConfig(env_id="Pendulum-v1", total_steps=400, eval_every=400, eval_episodes=1)
    started = tmp_path / "started"
    started.mkdir()
    (started / ".config.json.x1y2.tmp").write_bytes(b'{"form')  # an atomic write the kill interrupted
    assert run_to_budget(agent, cfg, started).metadata["status"] == "complete"
    assert sorted(p.name for p in started.iterdir() if p.name.startswith(".")) == []
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(runs.RunFolderError, match="is not empty and holds no hw4lib run"):
        run_to_budget(agent, cfg, foreign)
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]
