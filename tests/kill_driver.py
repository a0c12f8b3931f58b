"""Run or resume a small training run, optionally SIGKILLing itself at a chosen point.

    python tests/kill_driver.py RUN_DIR train|resume [KILL_POINT N]

KILL_POINT is where the process dies, the N-th time it gets there:
  checkpoint-write  halfway through writing checkpoint.pt's temporary file
  evaluation        at the start of an evaluation (mid-episode in the training env)
  episode-row       right after a training episode's CSV row is appended
  close             after the closing checkpoint is saved, before metadata.json says "complete"
  sigint            SIGINT (Ctrl-C) to itself at the start of an evaluation; the run goes on to its episode end
  sigint-twice      two SIGINTs there: the second stops at once
  sigterm           SIGTERM (kill, timeout, a batch scheduler) there: the same stop as Ctrl-C
  sigterm-twice     two SIGTERMs there: the second stops at once
  sigterm-episode   SIGTERM right after a training episode's CSV row is appended: in the episode's last step
  sigterm-progress  SIGTERM right after a periodic checkpoint's metadata.json says "running"

KILL_DRIVER_CHECKPOINT_EVERY in the environment replaces the run's checkpoint_every (200), KILL_DRIVER_ALGO the
algorithm (td3; ddpg: DDPGConfig with the same settings) and KILL_DRIVER_ENV the env (Pendulum-v1; Hopper-v5 for a
MuJoCo env, whose episodes end when the hopper falls). A train or resume stopped by Ctrl-C exits 130, by SIGTERM
143, as the CLI does.
"""

import os
import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import hw4lib.runs as runs  # noqa: E402
import hw4lib.training as training  # noqa: E402
from hw4lib import TrainConfig  # noqa: E402
from hw4lib.config import AGENT_CONFIGS  # noqa: E402

AGENT = AGENT_CONFIGS[os.environ.get("KILL_DRIVER_ALGO", "td3")](hidden_sizes=(16, 16), batch_size=16,
                                                                  learning_starts=150)
TRAIN = TrainConfig(env_id=os.environ.get("KILL_DRIVER_ENV", "Pendulum-v1"), total_steps=1400, eval_every=300,
                    eval_episodes=1,
                    checkpoint_every=int(os.environ.get("KILL_DRIVER_CHECKPOINT_EVERY", 200)))


def die_at(point: str, n: int) -> None:
    count = {"calls": 0}

    def hit() -> bool:
        count["calls"] += 1
        return count["calls"] == n

    def die() -> None:
        os.kill(os.getpid(), signal.SIGKILL)

    if point == "checkpoint-write":
        real = runs.atomic_write_bytes

        def write(path, data):
            if Path(path).name == runs.CHECKPOINT and hit():
                with open(Path(path).parent / f".{runs.CHECKPOINT}.partial.tmp", "wb") as f:
                    f.write(data[: len(data) // 2])
                    f.flush()
                    os.fsync(f.fileno())
                die()
            real(path, data)

        runs.atomic_write_bytes = write
    elif point == "evaluation":
        real_eval = training.evaluate
        training.evaluate = lambda *a, **k: die() if hit() else real_eval(*a, **k)
    elif point in ("sigint", "sigint-twice", "sigterm", "sigterm-twice"):
        real_eval = training.evaluate
        signum = signal.SIGTERM if point.startswith("sigterm") else signal.SIGINT

        def evaluate(*args, **kwargs):
            if hit():
                for _ in range(2 if point.endswith("-twice") else 1):
                    os.kill(os.getpid(), signum)  # Python runs the handler before the next bytecode
            return real_eval(*args, **kwargs)

        training.evaluate = evaluate
    elif point == "sigterm-episode":
        real_row = runs.append_csv_row

        def row(path, columns, values):
            real_row(path, columns, values)
            if Path(path).name == runs.EPISODES and hit():
                os.kill(os.getpid(), signal.SIGTERM)

        runs.append_csv_row = row
    elif point == "sigterm-progress":
        real_json = runs.write_json

        def write(path, data):
            real_json(path, data)
            if Path(path).name == runs.METADATA and data.get("status") == "running" and data.get("step") and hit():
                os.kill(os.getpid(), signal.SIGTERM)

        runs.write_json = write
    elif point == "episode-row":
        real_row = runs.append_csv_row

        def row(path, columns, values):
            real_row(path, columns, values)
            if Path(path).name == runs.EPISODES and hit():
                die()

        runs.append_csv_row = row
    elif point == "close":
        real_json = runs.write_json

        def write(path, data):
            if Path(path).name == runs.METADATA and data.get("status") == "complete" and hit():
                die()
            real_json(path, data)

        runs.write_json = write
    else:
        raise SystemExit(f"unknown kill point {point}")


if __name__ == "__main__":
    run_dir, mode = Path(sys.argv[1]), sys.argv[2]
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal, even if started with it ignored
    if len(sys.argv) > 3:
        die_at(sys.argv[3], int(sys.argv[4]))
    try:
        if mode == "train":
            training.train(AGENT, TRAIN, run_dir, progress=False)
        else:
            training.resume(run_dir, progress=False)
    except KeyboardInterrupt as exc:
        sys.exit(128 + (getattr(exc, "signum", None) or signal.SIGINT))
