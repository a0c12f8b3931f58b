"""Tests of hw4lib.render: real frames under each GL backend, a trained run on film (the same episodes,
the same returns as its evaluations.csv), mp4, filmstrip, the notebook/PDF output, the CLI and the
errors when no backend can load or the run is not a MuJoCo env.

MuJoCo binds its GL backend once per process, so everything that renders runs in a fresh subprocess
with its own MUJOCO_GL; this process only trains the tiny runs (which imports mujoco without a backend)
and checks files.
"""

from __future__ import annotations

import base64
import csv
import json
import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hw4lib import render as R  # noqa: E402
from tests import helpers  # noqa: E402

PACKAGES = ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libopengl0", "libosmesa6")
HOPPER_DT = 0.008  # Hopper-v5: frame_skip 4 x timestep 0.002
CHILD_TIMEOUT = 300  # generous: a child takes ~2 s on idle cores, much more beside a training run


def child_env(gl: str | None = None, env: dict | None = None) -> dict:
    """This process's environment with MUJOCO_GL ``gl`` or unset, the repo importable, and ``env``."""
    child = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    child["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    if gl is not None:
        child["MUJOCO_GL"] = gl
    child.update(env or {})
    return child


def run_child(code: str, *args: str, gl: str | None = None, env: dict | None = None,
              timeout: float = CHILD_TIMEOUT) -> subprocess.CompletedProcess:
    """Run ``code`` (``sys.argv[1:]`` = ``args``) in a fresh interpreter; MUJOCO_GL is ``gl`` or unset."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], env=child_env(gl, env),
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def last_json(proc: subprocess.CompletedProcess):
    assert proc.returncode == 0, proc.stderr
    assert_quiet(proc)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def unavailable(reason: str) -> None:
    helpers.unavailable(reason, "the GL packages with `make system-deps`")


def need_a_backend() -> str:
    working = [b for b in R.BACKENDS if R.probe_backend(b) is None]
    if not working:
        unavailable("no GL backend on this machine: " + "; ".join(f"{b}: {R.probe_backend(b)}" for b in R.BACKENDS))
    return working[0]


def test_a_missing_backend_skips_here_and_fails_under_ci(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="egl cannot render"):
        unavailable("egl cannot render on this machine")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="egl cannot render.*CI is set"):
        unavailable("egl cannot render on this machine")


def assert_quiet(proc) -> None:
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Exception ignored" not in proc.stderr, proc.stderr  # GL noise at exit


def read_mp4(path: Path) -> tuple[np.ndarray, dict]:
    import imageio.v2 as imageio

    with imageio.get_reader(path, format="FFMPEG") as reader:
        meta = reader.get_meta_data()
        frames = np.stack([frame for frame in reader])  # list(reader) trips on len() == inf
    return frames, meta


def orange_pixels(frame: np.ndarray) -> int:
    """Pixels of the hopper's orange body (the floor is grey, the sky blue)."""
    return int(((frame[..., 0].astype(int) - frame[..., 2]) > 80).sum())


def is_png(data: bytes) -> bool:
    return data[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------
# Frames under each backend
# --------------------------------------------------------------------------

RENDER_CHILD = """
import json, os, sys
import numpy as np
import hw4lib.render as R

assert "mujoco" not in sys.modules, "importing hw4lib.render imported mujoco"
backend = R.select_backend()
import mujoco
from hw4lib.rollout import run_episode

out = sys.argv[1]
env = R._film_env("Hopper-v5", 120, 120, quality=False)

def policy(obs):  # deterministic and strong enough to move the legs
    return np.array([1.0, -1.0, 1.0])

every = run_episode(env, policy, 0, frame_every=1, max_steps=10)
third = run_episode(env, policy, 0, frame_every=3, max_steps=10)
blind = run_episode(env, policy, 0, max_steps=10)
np.save(out + "/frames.npy", np.stack(every.frames))
np.save(out + "/third.npy", np.stack(third.frames))
R.write_mp4(every.frames, out + "/rollout.mp4", fps=25)

# The camera must follow the hopper: move it 5 m forward and look again; then the same with
# gymnasium's free camera, which must lose it (else the check above could not fail).
base = env.unwrapped
base.data.qpos[0] += 5.0
mujoco.mj_forward(base.model, base.data)
tracked = base.mujoco_renderer.camera_id
after = env.render()
base.mujoco_renderer.camera_id = -1
free_after = env.render()
base.data.qpos[0] -= 5.0
mujoco.mj_forward(base.model, base.data)
free_before = env.render()
base.mujoco_renderer.camera_id = tracked
before = env.render()
env.close()
np.save(out + "/moved.npy", np.stack([before, after, free_before, free_after]))
print(json.dumps({"backend": backend, "MUJOCO_GL": os.environ["MUJOCO_GL"], "length": every.length,
                  "rewards": [every.rewards.tolist(), third.rewards.tolist(), blind.rewards.tolist()],
                  "track": tracked, "track_id": mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_CAMERA, "track")}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("gl", ["egl", "osmesa", None], ids=["egl", "osmesa", "unset"])
def test_each_backend_renders_real_frames(gl, tmp_path):
    if gl is None:
        expected = need_a_backend()
    elif (reason := R.probe_backend(gl)) is not None:
        unavailable(f"{gl} cannot render on this machine: {reason}")
    info = last_json(run_child(RENDER_CHILD, str(tmp_path), gl=gl))
    assert info["backend"] == info["MUJOCO_GL"] == (gl or expected)
    assert info["track"] == info["track_id"] >= 0  # the model's "track" camera, not gymnasium's free one

    frames = np.load(tmp_path / "frames.npy")
    assert frames.dtype == np.uint8
    assert info["length"] >= 3
    assert frames.shape == (info["length"], 120, 120, 3)  # one frame before each step
    assert all(frame.std() > 20 for frame in frames), "a blank frame"
    assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 0.5, "the legs never moved"
    assert all(orange_pixels(frame) > 30 for frame in frames), "no hopper in a frame"

    # frame_every=3: the frames before steps 0, 3, 6, 9, the very same pictures; and rendering
    # does not touch the episode (same rewards as without frames)
    third = np.load(tmp_path / "third.npy")
    assert len(third) == math.ceil(info["length"] / 3)
    assert np.array_equal(third, frames[::3])
    assert info["rewards"][0] == info["rewards"][1] == info["rewards"][2]

    before, after, free_before, free_after = np.load(tmp_path / "moved.npy")
    assert orange_pixels(before) > 30
    assert orange_pixels(after) > 0.5 * orange_pixels(before), "the camera lost the hopper"
    assert orange_pixels(free_before) > 30 and orange_pixels(free_after) < 0.2 * orange_pixels(free_before), \
        "the free camera kept the moved hopper in view: moving it 5 m tests nothing"

    decoded, meta = read_mp4(tmp_path / "rollout.mp4")
    assert decoded.shape == frames.shape
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert np.abs(decoded.astype(int) - frames).mean() < 8  # RGB in, RGB out, no channel swap
    assert abs(orange_pixels(decoded[0]) - orange_pixels(frames[0])) < 0.3 * orange_pixels(frames[0])


# --------------------------------------------------------------------------
# A trained run on film
# --------------------------------------------------------------------------


def tiny_run(run_dir: Path, env_id: str, total_steps: int, eval_episodes: int) -> Path:
    from hw4lib.config import TD3Config, TrainConfig
    from hw4lib.training import train

    train(TD3Config(hidden_sizes=(16, 16), learning_starts=50, batch_size=16, buffer_size=1000),
          TrainConfig(env_id=env_id, total_steps=total_steps, eval_every=total_steps, eval_episodes=eval_episodes,
                      seed=0), run_dir, progress=False)
    return run_dir


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory) -> Path:
    """A real (tiny) TD3 run on Hopper-v5: 300 steps, one evaluation of 2 episodes at the end."""
    return tiny_run(tmp_path_factory.mktemp("hopper") / "run", "Hopper-v5", 300, 2)


def last_evaluation(run_dir: Path) -> list[str]:
    """The per-episode returns of the run's last evaluation, as evaluations.csv writes them."""
    with open(run_dir / "evaluations.csv", newline="") as f:
        return list(csv.DictReader(f))[-1]["returns"].split(";")


FILM_CHILD = """
import json, sys
from pathlib import Path
import torch
import hw4lib.render as R

run, out = sys.argv[1], Path(sys.argv[2])
torch.set_num_threads(2)  # not the run's: render_run must switch to its numerics and back
films = {"default": R.render_run(run, out / "default" / "hopper.mp4", episodes=2, width=64, height=64),
         "seed3": R.render_run(run, out / "seed3" / "hopper.mp4", episodes=2, seed=3, width=64, height=64),
         "fps50": R.render_run(run, out / "fps50" / "hopper.mp4", width=64, height=64, fps=50)}
threads = torch.get_num_threads()

# the same episodes without a camera, through the evaluation's own path
from hw4lib.envs import make_env
from hw4lib.rollout import evaluate, numerics
from hw4lib.runs import RunFolder, load_agent
cfg, env = RunFolder(run).train_config(), make_env("Hopper-v5")
with numerics(cfg):
    unfilmed = evaluate(load_agent(run), env, [3, 4]).tolist()
env.close()
print(json.dumps({"films": films, "threads_after": threads, "unfilmed_seed3": unfilmed,
                  "first_working": next(b for b in R.BACKENDS if R.probe_backend(b) is None)}))
"""


@pytest.fixture(scope="module")
def filmed(hopper_run, tmp_path_factory) -> tuple[dict, Path]:
    """render_run of the tiny run three ways, in one child: the run's own start states (2 episodes),
    seed=3 (2 episodes), fps=50 (1 episode)."""
    need_a_backend()
    out = tmp_path_factory.mktemp("films")
    return last_json(run_child(FILM_CHILD, str(hopper_run), str(out))), out


@pytest.mark.slow
def test_render_run_writes_one_video_and_filmstrip_per_episode(filmed):
    info, out = filmed
    assert sorted(p.name for p in (out / "default").iterdir()) == [
        "hopper_ep0.mp4", "hopper_ep0_filmstrip.png", "hopper_ep1.mp4", "hopper_ep1_filmstrip.png",
    ]  # and no temporary files left behind
    assert sorted(p.name for p in (out / "fps50").iterdir()) == ["hopper.mp4", "hopper_filmstrip.png"]
    for result in info["films"]["default"] + info["films"]["fps50"]:
        assert {"seed", "return", "length", "frames", "fps", "seconds", "video", "filmstrip", "backend"} == \
            result.keys()
        assert result["backend"] == info["first_working"]
        assert result["seconds"] > 0
        png = Path(result["filmstrip"]).read_bytes()
        assert is_png(png)
        from PIL import Image

        picks = min(8, result["frames"])  # thumbnails 160 px high, square frames, 4 px apart
        assert Image.open(Path(result["filmstrip"])).size == (picks * 164 - 4, 160)
    assert info["threads_after"] == 2  # the caller's torch settings are back


def test_render_run_replays_the_runs_last_evaluation(filmed, hopper_run):
    """One rollout path: the filmed episodes are the evaluation's, to the last digit evaluations.csv keeps."""
    info, _ = filmed
    from hw4lib.rollout import evaluation_seeds

    default = info["films"]["default"]
    assert [r["seed"] for r in default] == evaluation_seeds(0, 2)
    assert [f"{r['return']:.3f}" for r in default] == last_evaluation(hopper_run)
    (fps50,) = info["films"]["fps50"]
    assert fps50["seed"] == default[0]["seed"]
    assert fps50["return"] == default[0]["return"] and fps50["length"] == default[0]["length"]


def test_render_run_from_a_given_seed(filmed):
    info, out = filmed
    seed3 = info["films"]["seed3"]
    assert [r["seed"] for r in seed3] == [3, 4]
    assert [r["return"] for r in seed3] == info["unfilmed_seed3"]  # filming changes nothing
    assert sorted(p.name for p in (out / "seed3").iterdir()) == [
        "hopper_ep0.mp4", "hopper_ep0_filmstrip.png", "hopper_ep1.mp4", "hopper_ep1_filmstrip.png",
    ]


@pytest.mark.parametrize("which, every, fps", [("default", 5, 25.0), ("seed3", 5, 25.0), ("fps50", 2, 62.5)])
def test_render_run_video_plays_in_real_time(filmed, which, every, fps):
    """One frame every k = round(1 / (fps dt)) steps (fps 50 on Hopper: round(2.5) = 2), shown at 1 / (k dt)."""
    info, _ = filmed
    for result in info["films"][which]:
        assert result["frames"] == math.ceil(result["length"] / every)
        assert result["fps"] == pytest.approx(fps, abs=1e-9)
        decoded, meta = read_mp4(Path(result["video"]))
        assert decoded.shape == (result["frames"], 64, 64, 3)
        assert meta["codec"] == "h264" and meta["fps"] == pytest.approx(fps, rel=1e-3)
        assert len(decoded) / meta["fps"] == pytest.approx(result["length"] * HOPPER_DT, abs=1 / fps)
        assert all(frame.std() > 20 for frame in decoded), "a blank frame"  # (64 px: too few for orange_pixels)


@pytest.mark.slow
def test_cli_render_end_to_end(hopper_run, tmp_path):
    need_a_backend()
    out = tmp_path / "clip" / "hopper.mp4"
    proc = subprocess.run([sys.executable, "-m", "hw4lib", "render", str(hopper_run), "--out", str(out),
                           "--width", "64", "--height", "64"], env=child_env(), capture_output=True, text=True,
                          timeout=CHILD_TIMEOUT, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert_quiet(proc)
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout  # one line per episode
    assert "return" in lines[0] and "fps 25.0" in lines[0]
    printed = float(re.search(r"(?:^|, )return (-?[0-9.]+)(?:,|$)", lines[0]).group(1))
    assert printed == pytest.approx(float(last_evaluation(hopper_run)[0]), abs=0.05 + 1e-3)  # printed as .1f
    assert sorted(p.name for p in out.parent.iterdir()) == ["hopper.mp4", "hopper_filmstrip.png"]
    assert read_mp4(out)[0].shape[1:] == (64, 64, 3)


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory) -> Path:
    return tiny_run(tmp_path_factory.mktemp("pendulum") / "run", "Pendulum-v1", 60, 1)


REFUSE_CHILD = """
import json, sys
import hw4lib.render as R
from hw4lib.errors import UsageError
try:
    R.render_run(sys.argv[1], sys.argv[2], width=64, height=64)
except UsageError as err:
    print(json.dumps({"type": type(err).__name__, "message": str(err)}))
"""


def assert_refused(proc, out: Path) -> None:
    info = last_json(proc)
    assert info["type"] == "UsageError"
    assert "not a MuJoCo env" in info["message"] and "Pendulum-v1" in info["message"]
    assert "\n" not in info["message"]
    assert not out.parent.exists()  # nothing written


def test_render_run_refuses_a_non_mujoco_run(pendulum_run, tmp_path):
    need_a_backend()
    out = tmp_path / "videos" / "pendulum.mp4"
    assert_refused(run_child(REFUSE_CHILD, str(pendulum_run), str(out)), out)


def test_render_run_refuses_a_non_mujoco_run_even_without_gl(pendulum_run, tmp_path, no_gl_libraries):
    out = tmp_path / "videos" / "pendulum.mp4"
    assert_refused(run_child(REFUSE_CHILD, str(pendulum_run), str(out), env=no_gl_libraries), out)


# --------------------------------------------------------------------------
# The clear error
# --------------------------------------------------------------------------


@pytest.fixture
def no_gl_libraries(tmp_path) -> dict:
    """LD_LIBRARY_PATH with broken stand-ins for every GL library name that
    ctypes or PyOpenGL tries, so that neither EGL nor OSMesa can load."""
    fake = tmp_path / "fake-gl-libs"
    fake.mkdir()
    for stem in ("EGL", "OSMesa", "OpenGL", "GL"):
        for suffix in [""] + [f".{i}" for i in range(10)]:
            (fake / f"lib{stem}.so{suffix}").write_text("not a shared library\n")
    return {"LD_LIBRARY_PATH": str(fake)}


@pytest.mark.slow
def test_no_backend_gives_one_clear_line(no_gl_libraries):
    code = """
    import hw4lib.render as R
    assert issubclass(R.RenderBackendError, RuntimeError)
    R.select_backend()
    """
    proc = run_child(code, env=no_gl_libraries)
    assert proc.returncode == 1
    # The uncaught error is a single traceback of select_backend itself, with
    # no chained GL exceptions and no ctypes or PyOpenGL noise.
    assert proc.stderr.count("Traceback") == 1, proc.stderr
    assert "During handling" not in proc.stderr and "site-packages" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("hw4lib.render.RenderBackendError: no offscreen OpenGL backend works here")
    for package in PACKAGES:
        assert package in last


@pytest.mark.parametrize(
    "gl, env_key, packages",
    [
        ("osmesa", "libs", ("libosmesa6",)),
        ("egl", "libs", PACKAGES[:4]),
        # libEGL loads, but glvnd finds no vendor driver (libegl-mesa0 missing).
        ("egl", "no-vendor", PACKAGES[:4]),
    ],
    ids=["osmesa-missing", "egl-missing", "egl-without-mesa-driver"],
)
def test_missing_requested_backend_names_its_packages(gl, env_key, packages, no_gl_libraries,
                                                      monkeypatch, capfd):
    # In this process: the probes are subprocesses anyway, and they inherit
    # the broken environment set here. Whether this pytest process imported
    # mujoco (the tiny runs above do) is beside the point.
    monkeypatch.setattr(R, "_PROBED", {})
    monkeypatch.setattr(R, "_mujoco_bound_backend", lambda: None)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setenv("MUJOCO_GL", gl)
    if env_key == "libs":
        monkeypatch.setenv("LD_LIBRARY_PATH", no_gl_libraries["LD_LIBRARY_PATH"])
    else:
        monkeypatch.setenv("__EGL_VENDOR_LIBRARY_FILENAMES", "/nonexistent.json")
    with pytest.raises(R.RenderBackendError) as caught:
        R.select_backend()
    message = str(caught.value)
    assert caught.value.__cause__ is None and caught.value.__context__ is None
    assert "\n" not in message
    assert message.startswith(f"MUJOCO_GL={gl} does not work here ({gl}: ")
    for package in packages:
        assert package in message
    assert os.environ["MUJOCO_GL"] == gl  # left as it was
    out, err = capfd.readouterr()
    assert out == err == ""  # no GL noise leaks from the probe


def test_backend_cannot_change_after_mujoco_is_imported():
    code = """
    import os, sys
    os.environ["MUJOCO_GL"] = "osmesa"
    import mujoco
    import hw4lib.render as R
    assert R.select_backend() == "osmesa"  # adopts what mujoco bound
    try:
        R.select_backend("egl")
    except R.RenderBackendError as err:
        print(err)
    """
    proc = run_child(code, gl=None)
    assert proc.returncode == 0, proc.stderr
    message = proc.stdout.strip()
    assert message.startswith("mujoco was already imported with MUJOCO_GL=osmesa")
    assert "before anything imports mujoco" in message


@pytest.mark.slow
def test_mujoco_imported_without_a_backend_is_explained():
    # What a notebook hits when it makes a Hopper env before rendering.
    code = """
    import gymnasium as gym
    gym.make("Hopper-v5").close()
    import hw4lib.render as R
    try:
        R.select_backend()
    except R.RenderBackendError as err:
        print(err)
    """
    proc = run_child(code, gl=None)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().startswith("mujoco was already imported with MUJOCO_GL unset (glfw")


# --------------------------------------------------------------------------
# Files and notebook output (no GL needed)
# --------------------------------------------------------------------------


def moving_square(t: int = 17, h: int = 48, w: int = 64) -> np.ndarray:
    frames = np.zeros((t, h, w, 3), dtype=np.uint8)
    frames[..., 2] = 90
    for i in range(t):
        frames[i, 10:30, 2 * i : 2 * i + 16] = (255, 160, 30)
    return frames


@pytest.mark.parametrize("fps", [25, 62.5])
def test_write_mp4_reads_back(tmp_path, fps):
    frames = moving_square()
    path = R.write_mp4(frames, tmp_path / "sub" / "square.mp4", fps=fps)
    assert path == tmp_path / "sub" / "square.mp4"
    decoded, meta = read_mp4(path)
    assert decoded.shape == frames.shape
    assert meta["fps"] == pytest.approx(fps, rel=1e-3) and meta["codec"] == "h264"
    assert meta["pix_fmt"].startswith("yuv420p")
    assert np.abs(decoded.astype(int) - frames).mean() < 8
    assert [p.name for p in path.parent.iterdir()] == ["square.mp4"]


def test_write_mp4_is_atomic(tmp_path, monkeypatch):
    import imageio.v2 as imageio

    path = R.write_mp4(moving_square(), tmp_path / "clip.mp4", fps=25)
    original = path.read_bytes()

    def frames_then_failure():
        yield from moving_square(5)
        raise RuntimeError("renderer crashed")

    with pytest.raises(RuntimeError, match="renderer crashed"):
        R.write_mp4(frames_then_failure(), path, fps=25)
    with pytest.raises(ValueError, match="uint8"):
        R.write_mp4(moving_square().astype(np.float32), path, fps=25)
    with pytest.raises(ValueError, match="uint8"):
        R.write_mp4([], path, fps=25)

    # ffmpeg dies half-way through the encoding: it wrote a hidden sibling, never the target
    real_get_writer, written_to = imageio.get_writer, []

    def failing_writer(target, **kwargs):
        writer, count = real_get_writer(target, **kwargs), [0]
        written_to.append(Path(target))
        append = writer.append_data

        def append_data(frame):
            count[0] += 1
            if count[0] > 3:
                raise OSError("ffmpeg died")
            append(frame)

        writer.append_data = append_data
        return writer

    monkeypatch.setattr(imageio, "get_writer", failing_writer)
    with pytest.raises(OSError, match="ffmpeg died"):
        R.write_mp4(moving_square(), path, fps=25)
    (target,) = written_to
    assert target.parent == path.parent and target.name.startswith(".") and target.suffix == ".mp4"
    assert path.read_bytes() == original  # the old file is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]  # no temp files


def test_filmstrip_picks_evenly_spaced_labelled_frames():
    colours = np.linspace(60, 200, 30).astype(np.uint8)
    frames = np.repeat(colours[:, None, None, None], 3, axis=3) * np.ones((30, 60, 80, 3), np.uint8)
    steps = [5 * i for i in range(30)]
    strip = R.filmstrip(frames, steps, n=8, height=40, gap=4)
    tw = round(80 * 40 / 60)
    assert strip.dtype == np.uint8 and strip.shape == (40, 8 * tw + 7 * 4, 3)
    # First and last frames are in; each bottom-right corner shows its frame.
    assert (strip[-2, tw - 2] == colours[0]).all()
    assert (strip[-2, -2] == colours[-1]).all()
    assert (strip[:, tw: tw + 4] == 255).all()  # the white gap
    # The label box (black, white text) sits top-left of each thumbnail.
    corner = strip[:12, :24]
    assert (corner < 10).any() and (corner > 200).any()
    # The labels are the steps given: other steps, other labels, same pictures.
    other = R.filmstrip(frames, [1000 * s for s in steps], n=8, height=40, gap=4)
    assert (other[:, tw + 4:] != strip[:, tw + 4:]).any()  # t=0 is t=0 in both: the first thumbnail may agree
    assert (other[-2] == strip[-2]).all()
    assert R.filmstrip(frames[:3], steps[:3], n=8, height=60).shape == (60, 3 * 80 + 2 * 4, 3)


def notebook_result(tmp_path: Path) -> dict:
    """A result dict as render_run returns it, with files written by write_mp4 and filmstrip."""
    from PIL import Image

    frames = moving_square()
    video = R.write_mp4(frames, tmp_path / "hopper.mp4", fps=25)
    strip = tmp_path / "hopper_filmstrip.png"
    Image.fromarray(R.filmstrip(frames, list(range(len(frames))))).save(strip)
    return {"video": str(video), "filmstrip": str(strip)}


def test_notebook_output_has_video_for_jupyter_and_png_for_the_pdf(tmp_path):
    result = notebook_result(tmp_path)
    video = R.video_display(result)
    assert isinstance(video, R.RolloutVideo) and video.caption == "hopper.mp4"
    bundle = video._repr_mimebundle_()
    assert "<video" in bundle["text/html"] and "controls" in bundle["text/html"]
    payload = bundle["text/html"].split("data:video/mp4;base64,", 1)[1].split('"', 1)[0]
    assert base64.b64decode(payload) == Path(result["video"]).read_bytes()
    assert base64.b64decode(payload)[4:8] == b"ftyp"  # an mp4
    assert base64.b64decode(bundle["image/png"]) == Path(result["filmstrip"]).read_bytes()
    assert is_png(base64.b64decode(bundle["image/png"]))
    assert bundle["text/plain"].startswith("<hopper.mp4: mp4 of")

    # What IPython's display() publishes, and what nbconvert's LaTeX exporter
    # keeps of it: the filmstrip, never the HTML.
    import nbconvert
    import nbformat
    from IPython.core.formatters import DisplayFormatter

    data, metadata = DisplayFormatter().format(video)
    assert {"text/html", "image/png"} <= data.keys()
    notebook = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("video_display(result)")
    cell.outputs = [nbformat.v4.new_output("display_data", data=data, metadata=metadata)]
    notebook.cells = [cell]
    latex, resources = nbconvert.LatexExporter().from_notebook_node(notebook)
    assert "\\includegraphics" in latex
    assert "<video" not in latex and "IPython.core.display" not in latex
    pngs = [blob for name, blob in resources["outputs"].items() if name.endswith(".png")]
    assert len(pngs) == 1 and is_png(pngs[0])


def test_rollout_video_caption():
    video = R.RolloutVideo(b"\x00" * 2_500_000, b"\x89PNG\r\n\x1a\n", caption="seed 3")
    assert video._repr_mimebundle_()["text/plain"] == "<seed 3: mp4 of 2.5 MB and a filmstrip>"
