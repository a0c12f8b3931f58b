"""Tests of hw4lib.render: real frames under each GL backend, mp4, filmstrip,
the notebook/PDF output and the error when no backend can load.

MuJoCo binds its GL backend once per process, so everything that renders runs
in a fresh subprocess with its own MUJOCO_GL.
"""

from __future__ import annotations

import base64
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hw4lib import render as R  # noqa: E402

PACKAGES = ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libopengl0", "libosmesa6")


def run_child(code: str, *, gl: str | None = None, env: dict | None = None, timeout: float = 120):
    """Run ``code`` in a fresh interpreter; MUJOCO_GL is ``gl`` or unset."""
    child_env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    child_env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    if gl is not None:
        child_env["MUJOCO_GL"] = gl
    child_env.update(env or {})
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env=child_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def unavailable(reason: str) -> None:
    """Skip a test this machine cannot run, except under CI (``CI`` set): CI installs the GL packages
    (`make system-deps`), so there a missing backend is a broken one and must fail, not hide in a skip."""
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI is set, and CI installs the GL packages: a missing backend is a failure there)")
    pytest.skip(reason)


def test_a_missing_backend_skips_here_and_fails_under_ci(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="egl cannot render"):
        unavailable("egl cannot render on this machine")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="egl cannot render.*CI is set"):
        unavailable("egl cannot render on this machine")


def assert_quiet(proc) -> None:
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Exception ignored" not in proc.stderr, proc.stderr  # ctypes noise at exit


def read_mp4(path: Path) -> tuple[np.ndarray, dict]:
    import imageio.v2 as imageio

    with imageio.get_reader(path, format="FFMPEG") as reader:
        meta = reader.get_meta_data()
        frames = np.stack([frame for frame in reader])  # list(reader) trips on len() == inf
    return frames, meta


def orange_pixels(frame: np.ndarray) -> int:
    """Pixels of the hopper's orange body (the floor is grey, the sky blue)."""
    return int(((frame[..., 0].astype(int) - frame[..., 2]) > 80).sum())


# --------------------------------------------------------------------------
# Rendering under each backend
# --------------------------------------------------------------------------

RENDER_CHILD = """
import json, sys
import numpy as np
import hw4lib.render as R

assert "mujoco" not in sys.modules, "importing hw4lib.render imported mujoco"
backend = R.select_backend()

def policy(obs):  # deterministic and strong enough to move the legs
    return np.array([1.0, -1.0, 1.0])

rollout = R.rollout_frames(policy, seed=0, width=120, height=120, max_steps=10)
np.save(sys.argv[1] + "/frames.npy", rollout.frames)
R.write_mp4(rollout.frames, sys.argv[1] + "/rollout.mp4", fps=50)

# The camera must follow the hopper: move it 5 m forward and look again.
import gymnasium as gym, mujoco
env = gym.make("Hopper-v5")
env.reset(seed=0)
with R.OffscreenRenderer(env, 120, 120) as renderer:
    before = renderer.render()
    env.unwrapped.data.qpos[0] += 5.0
    mujoco.mj_forward(env.unwrapped.model, env.unwrapped.data)
    after = renderer.render()
env.close()
np.save(sys.argv[1] + "/moved.npy", np.stack([before, after]))
print(json.dumps({"backend": backend, "length": rollout.length,
                  "return": rollout.episode_return, "MUJOCO_GL": __import__("os").environ["MUJOCO_GL"]}))
"""


@pytest.mark.parametrize("gl", ["egl", "osmesa", None], ids=["egl", "osmesa", "unset"])
def test_each_backend_renders_real_frames(gl, tmp_path):
    if gl is not None and (reason := R.probe_backend(gl)) is not None:
        unavailable(f"{gl} cannot render on this machine: {reason}")
    proc = run_child(RENDER_CHILD.replace("sys.argv[1]", repr(str(tmp_path))), gl=gl)
    assert proc.returncode == 0, proc.stderr
    assert_quiet(proc)
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    expected = gl or next(b for b in R.BACKENDS if R.probe_backend(b) is None)
    assert info["backend"] == info["MUJOCO_GL"] == expected

    frames = np.load(tmp_path / "frames.npy")
    assert frames.dtype == np.uint8
    assert frames.shape == (info["length"] + 1, 120, 120, 3)
    assert info["length"] >= 3
    assert all(frame.std() > 20 for frame in frames), "a blank frame"
    assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 0.5, "the legs never moved"
    assert orange_pixels(frames[0]) > 30, "no hopper in the first frame"

    before, after = np.load(tmp_path / "moved.npy")
    assert orange_pixels(after) > 0.5 * orange_pixels(before), "the camera lost the hopper"

    decoded, meta = read_mp4(tmp_path / "rollout.mp4")
    assert decoded.shape == frames.shape
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    # Colours survive the round trip (RGB in, RGB out, no channel swap).
    assert np.abs(decoded.astype(int) - frames).mean() < 8


def test_render_run_uses_the_trained_agent_deterministically(tmp_path):
    if all(R.probe_backend(b) is not None for b in R.BACKENDS):
        unavailable("no GL backend on this machine")
    code = f"""
    import json, sys, types
    import numpy as np
    import hw4lib, hw4lib.render as R

    explore_flags = []

    class Agent:
        def act(self, obs, explore=True):
            explore_flags.append(explore)
            assert isinstance(obs, np.ndarray)
            return np.full(3, 0.5, dtype=np.float32)

    hw4lib.load_agent = lambda run_dir: Agent()
    try:
        import hw4lib.runs as runs
    except ImportError:  # not written yet: stand in for it
        runs = sys.modules["hw4lib.runs"] = hw4lib.runs = types.ModuleType("hw4lib.runs")
    runs.read_train_config = lambda run_dir: types.SimpleNamespace(env_id="Hopper-v5")

    results = R.render_run({str(tmp_path)!r}, {str(tmp_path / "videos" / "hopper.mp4")!r},
                           episodes=2, seed=3, width=64, height=64, max_steps=5)
    assert explore_flags and not any(explore_flags), explore_flags
    print(json.dumps(results))
    """
    proc = run_child(code)
    assert proc.returncode == 0, proc.stderr
    assert_quiet(proc)
    results = json.loads(proc.stdout.strip().splitlines()[-1])

    folder = tmp_path / "videos"
    assert sorted(p.name for p in folder.iterdir()) == [
        "hopper_ep0.mp4", "hopper_ep0_filmstrip.png", "hopper_ep1.mp4", "hopper_ep1_filmstrip.png",
    ]  # and no temporary files left behind
    assert [r["seed"] for r in results] == [3, 4]
    for i, result in enumerate(results):
        assert {"return", "length", "frames", "seconds", "fps"} <= result.keys()
        assert 1 <= result["length"] <= 5 and result["frames"] == result["length"] + 1
        assert result["seconds"] > 0 and result["fps"] > 0
        decoded, _ = read_mp4(folder / f"hopper_ep{i}.mp4")
        assert decoded.shape == (result["frames"], 64, 64, 3)
        assert Path(result["filmstrip"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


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
    # mujoco (other test files make envs) is beside the point.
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


def test_write_mp4_reads_back(tmp_path):
    frames = moving_square()
    path = R.write_mp4(frames, tmp_path / "sub" / "square.mp4", fps=25)
    decoded, meta = read_mp4(path)
    assert decoded.shape == frames.shape
    assert meta["fps"] == 25 and meta["codec"] == "h264"
    assert np.abs(decoded.astype(int) - frames).mean() < 8
    assert [p.name for p in path.parent.iterdir()] == ["square.mp4"]


def test_write_mp4_is_atomic(tmp_path):
    path = R.write_mp4(moving_square(), tmp_path / "clip.mp4")
    original = path.read_bytes()

    def frames_then_failure():
        yield from moving_square(5)
        raise RuntimeError("renderer crashed")

    with pytest.raises(RuntimeError, match="renderer crashed"):
        R.write_mp4(frames_then_failure(), path)
    with pytest.raises(ValueError, match="uint8"):
        R.write_mp4(moving_square().astype(np.float32), path)
    assert path.read_bytes() == original  # the old file is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]  # no temp files


def test_filmstrip_picks_evenly_spaced_labelled_frames(tmp_path):
    colours = np.linspace(60, 200, 30).astype(np.uint8)
    frames = np.repeat(colours[:, None, None, None], 3, axis=3) * np.ones((30, 60, 80, 3), np.uint8)
    strip = R.filmstrip(frames, n=8, height=40, gap=4)
    tw = round(80 * 40 / 60)
    assert strip.dtype == np.uint8 and strip.shape == (40, 8 * tw + 7 * 4, 3)
    # First and last frames are in; each bottom-right corner shows its frame.
    assert (strip[-2, tw - 2] == colours[0]).all()
    assert (strip[-2, -2] == colours[-1]).all()
    # The label box (black, white text) sits top-left of each thumbnail.
    corner = strip[:12, :24]
    assert (corner < 10).any() and (corner > 200).any()
    assert R.filmstrip(frames[:3], n=8, height=None).shape == (60, 3 * 80 + 2 * 4, 3)

    path = R.save_filmstrip(frames, tmp_path / "strip.png", n=4)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_notebook_output_has_video_for_jupyter_and_png_for_the_pdf():
    rollout = R.Rollout(frames=moving_square(), episode_return=12.5, length=16, env_id="Hopper-v5")
    video = R.show_rollout(rollout, fps=25)
    bundle = video._repr_mimebundle_()
    assert "<video" in bundle["text/html"] and "controls" in bundle["text/html"]
    payload = bundle["text/html"].split("data:video/mp4;base64,", 1)[1].split('"', 1)[0]
    assert base64.b64decode(payload)[4:8] == b"ftyp"  # an mp4
    assert base64.b64decode(bundle["image/png"])[:8] == b"\x89PNG\r\n\x1a\n"

    # What IPython's display() publishes, and what nbconvert's LaTeX exporter
    # keeps of it: the filmstrip, never the HTML.
    nbformat = pytest.importorskip("nbformat")
    nbconvert = pytest.importorskip("nbconvert")
    from IPython.core.formatters import DisplayFormatter

    data, metadata = DisplayFormatter().format(video)
    assert {"text/html", "image/png"} <= data.keys()
    notebook = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("show_rollout(rollout)")
    cell.outputs = [nbformat.v4.new_output("display_data", data=data, metadata=metadata)]
    notebook.cells = [cell]
    latex, resources = nbconvert.LatexExporter().from_notebook_node(notebook)
    assert "\\includegraphics" in latex
    assert "<video" not in latex and "IPython.core.display" not in latex
    pngs = [blob for name, blob in resources["outputs"].items() if name.endswith(".png")]
    assert len(pngs) == 1 and pngs[0][:8] == b"\x89PNG\r\n\x1a\n"
