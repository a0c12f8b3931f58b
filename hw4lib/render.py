"""Offscreen videos of a policy on a MuJoCo env (issue 4), on any Linux box.

The report shows what the trained Hopper does. This module renders an episode
without a display and without a GPU, through one of MuJoCo's two offscreen
OpenGL backends:

* ``egl``: EGL with Mesa's llvmpipe software rasteriser (Debian packages
  libegl1, libegl-mesa0, libgl1-mesa-dri, libopengl0);
* ``osmesa``: off-screen Mesa (Debian package libosmesa6).

MuJoCo binds its backend when ``mujoco`` is first imported, from the
``MUJOCO_GL`` environment variable, so ``select_backend`` must run before
anything imports mujoco (``gymnasium.make("Hopper-v5")`` does). Every public
function here that renders calls it first. Nothing in this module imports
mujoco or gymnasium's MuJoCo envs at import time.

Speed: on a CPU, llvmpipe spends most of a frame on shadows, reflections and
4x multisampling. The default drops all three (about 100 frames/s at 480x480
here, against about 12 with them); ``quality=True`` keeps MuJoCo's defaults.

The notebook helper returns one display output that carries an HTML5 video
(for Jupyter) and a PNG filmstrip (for the PDF: nbconvert's LaTeX exporter
never uses ``text/html`` and picks ``image/png`` instead).
"""

from __future__ import annotations

import base64
import dataclasses
import io
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UsageError, UserFacingError

__all__ = [
    "BACKENDS",
    "DEBIAN_PACKAGES",
    "OffscreenRenderer",
    "RenderBackendError",
    "Rollout",
    "RolloutVideo",
    "filmstrip",
    "probe_backend",
    "render_policy",
    "render_run",
    "rollout_frames",
    "save_filmstrip",
    "select_backend",
    "show_rollout",
    "video_display",
    "write_mp4",
]

BACKENDS = ("egl", "osmesa")
"""Offscreen backends, in the order ``select_backend`` tries them."""

DEBIAN_PACKAGES = {
    "egl": ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libopengl0"),
    "osmesa": ("libosmesa6",),
}
"""What each backend needs on Debian/Ubuntu. libgl1-mesa-dri is not a
dependency of libegl-mesa0, so it has to be named."""

Policy = Callable[[np.ndarray], np.ndarray]


class RenderBackendError(UserFacingError):
    """No offscreen OpenGL backend can be used; the message says what to do."""


# --------------------------------------------------------------------------
# Backend choice
# --------------------------------------------------------------------------

# Run in a fresh interpreter, so that a backend that fails (or half-loads GL
# libraries) cannot leave anything behind in the caller. It first loads the
# shared libraries with ctypes, for a short reason when a package is missing,
# then creates and frees the GL context exactly as mujoco.Renderer will.
# Cost: about 0.25 s (mostly `import mujoco`), once per backend per process.
_PROBE_SCRIPT = r"""
import ctypes, sys
backend = sys.argv[1]

def report(message):
    sys.stdout.write("HW4LIB-PROBE " + message + "\n")
    sys.stdout.flush()

def load(stem):
    # The names PyOpenGL tries, in its order.
    names = ["lib%s.so" % stem] + ["lib%s.so.%d" % (stem, i) for i in range(9, -1, -1)]
    errors = []
    for name in names:
        try:
            ctypes.CDLL(name, mode=ctypes.RTLD_GLOBAL)
            return None
        except OSError as err:
            errors.append(str(err))
    odd = [e.rsplit("/", 1)[-1] for e in errors if "No such file" not in e]
    return odd[0] if odd else "lib%s.so not found" % stem

problem = load({"egl": "EGL", "osmesa": "OSMesa"}[backend])
if problem:
    report("fail " + problem)
    raise SystemExit(0)
try:
    import mujoco
    context = mujoco.GLContext(16, 16)
    context.make_current()
    context.free()
except BaseException as err:
    text = " ".join(str(err).split()) or "no message"
    report("fail %s: %s" % (type(err).__name__, text))
    raise SystemExit(0)
report("ok")
"""

_PROBED: dict[str, str | None] = {}


def probe_backend(name: str, *, timeout: float = 120.0) -> str | None:
    """Return None if backend ``name`` can render here, else a one-line reason.

    The probe runs in a subprocess (see ``_PROBE_SCRIPT``) and its answer is
    cached for the life of this process.
    """
    if name not in BACKENDS:
        raise UsageError(f"unknown backend {name!r}; expected one of {BACKENDS}")
    if name not in _PROBED:
        env = dict(os.environ, MUJOCO_GL=name, PYOPENGL_PLATFORM=name)
        try:
            proc = subprocess.run(
                [sys.executable, "-I", "-c", _PROBE_SCRIPT, name],
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
            )
        except subprocess.TimeoutExpired:
            _PROBED[name] = f"probe took longer than {timeout:.0f} s"
        else:
            lines = [
                line[len("HW4LIB-PROBE ") :]
                for line in proc.stdout.splitlines()
                if line.startswith("HW4LIB-PROBE ")
            ]
            if lines and lines[-1] == "ok":
                _PROBED[name] = None
            elif lines:
                _PROBED[name] = _shorten(lines[-1].removeprefix("fail "))
            else:
                _PROBED[name] = f"probe process died (exit status {proc.returncode})"
    return _PROBED[name]


def _shorten(text: str, limit: int = 160) -> str:
    # mujoco wraps a failed EGL import as "Failed to import OpenGL backend
    # (MUJOCO_GL='egl'): <the real reason>. Ensure that ..."; keep the reason.
    marker = "Failed to import OpenGL backend"
    if marker in text and "): " in text:
        text = text.split("): ", 1)[1].split(". Ensure that", 1)[0]
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _mujoco_bound_backend() -> str | None:
    """The backend an already-imported mujoco bound, or None if not imported."""
    mujoco = sys.modules.get("mujoco")
    if mujoco is None:
        return None
    module = getattr(getattr(mujoco, "GLContext", None), "__module__", "") or ""
    for name in ("egl", "osmesa", "glfw", "cgl", "wgl"):
        if module.startswith(f"mujoco.{name}"):
            return name
    return "none"  # imported, but its GL backend failed to load or is disabled


def _install_hint(names: Iterable[str]) -> str:
    parts = [
        f"apt-get install {' '.join(DEBIAN_PACKAGES[n])} ({'EGL' if n == 'egl' else 'OSMesa'})"
        for n in names
    ]
    return "install the Debian packages: " + " or ".join(parts)


def select_backend(preferred: str | None = None) -> str:
    """Choose the offscreen OpenGL backend and set ``MUJOCO_GL`` for it.

    ``preferred`` (e.g. the CLI's ``--backend``) wins over ``MUJOCO_GL``;
    with neither, EGL is tried and then OSMesa. The choice is checked by
    creating a GL context in a subprocess, then ``MUJOCO_GL`` and
    ``PYOPENGL_PLATFORM`` are set in ``os.environ``. Call it before anything
    imports mujoco: mujoco binds its backend at import.

    Returns "egl" or "osmesa". Raises ``RenderBackendError`` (one line naming
    the Debian packages) when nothing works, or when mujoco was already
    imported with another backend.
    """
    requested = (preferred or os.environ.get("MUJOCO_GL", "")).strip().lower() or None
    if requested is not None and requested not in BACKENDS:
        raise RenderBackendError(
            f"MUJOCO_GL={requested!r} cannot render without a display; use 'egl' or "
            "'osmesa', or leave MUJOCO_GL unset to pick one"
        )

    bound = _mujoco_bound_backend()
    if bound is not None:
        if bound in BACKENDS and requested in (None, bound):
            _set_environment(bound)
            return bound
        how = "MUJOCO_GL unset (glfw, which needs a display)" if bound == "glfw" else (
            f"MUJOCO_GL={bound}" if bound != "none" else "no working GL backend"
        )
        raise RenderBackendError(
            f"mujoco was already imported with {how}, so it cannot render with "
            f"{requested or 'egl/osmesa'}; call hw4lib.render.select_backend() (or set "
            f"MUJOCO_GL={requested or 'egl'}) before anything imports mujoco or makes a MuJoCo env"
        )

    candidates = (requested,) if requested else BACKENDS
    reasons: dict[str, str] = {}
    for name in candidates:
        reason = probe_backend(name)
        if reason is None:
            _set_environment(name)
            return name
        reasons[name] = reason

    why = "; ".join(f"{name}: {reason}" for name, reason in reasons.items())
    hint = _install_hint(candidates)
    if requested is None:
        what = "no offscreen OpenGL backend works here"
    elif preferred:
        what, hint = f"the {requested} backend does not work here", hint + ", or choose the other backend"
    else:
        what, hint = f"MUJOCO_GL={requested} does not work here", hint + ", or unset MUJOCO_GL to try the other backend"
    raise RenderBackendError(f"{what} ({why}); {hint}")


def _set_environment(name: str) -> None:
    platform = os.environ.get("PYOPENGL_PLATFORM")
    if "OpenGL.platform" in sys.modules and platform != name:
        raise RenderBackendError(
            f"PyOpenGL was already imported with PYOPENGL_PLATFORM={platform or 'unset'}, "
            f"so MuJoCo cannot render with {name}; choose the backend before importing OpenGL"
        )
    os.environ["MUJOCO_GL"] = name
    os.environ["PYOPENGL_PLATFORM"] = name


# --------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------


class OffscreenRenderer:
    """Renders a gymnasium MuJoCo env from a camera that follows the robot.

    Gymnasium's own Hopper-v5 camera is a free camera fixed at the start
    (its ``trackbodyid`` is ignored for that camera type), so a hopper that
    moves forward leaves the picture. Here the camera keeps the env's default
    distance, azimuth, elevation and look-at height, and its look-at point
    follows the robot's centre of mass in x and y.

    ``quality=False`` turns off shadows, reflections and multisampling (about
    8x faster on llvmpipe); ``samples`` overrides the multisampling alone.
    """

    def __init__(
        self,
        env: Any,
        width: int = 480,
        height: int = 480,
        *,
        quality: bool = False,
        samples: int | None = None,
    ) -> None:
        import mujoco  # select_backend() must have run: mujoco binds GL now

        base = env.unwrapped
        model, data = getattr(base, "model", None), getattr(base, "data", None)
        if not isinstance(model, mujoco.MjModel) or not isinstance(data, mujoco.MjData):
            name = env.spec.id if getattr(env, "spec", None) else type(base).__name__
            raise UsageError(f"{name} is not a MuJoCo env; only MuJoCo envs can be rendered here")
        self._data = data

        # The offscreen buffer must hold the frame; the model's default is 640x480.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        # Multisampling is read when the GL context is made; restore it after.
        saved_samples = model.vis.quality.offsamples
        if samples is None:
            samples = saved_samples if quality else 0
        model.vis.quality.offsamples = samples
        try:
            self._renderer = mujoco.Renderer(model, height=height, width=width)
        finally:
            model.vis.quality.offsamples = saved_samples
        if not quality:
            flags = self._renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

        config = dict(getattr(getattr(base, "mujoco_renderer", None), "default_cam_config", None) or {})
        self._body = 1 if model.nbody > 1 else 0  # the root body's subtree: the whole robot
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.distance = float(config.get("distance", 1.5 * model.stat.extent))
        camera.azimuth = float(config.get("azimuth", 90.0))
        camera.elevation = float(config.get("elevation", -20.0))
        lookat = np.asarray(config.get("lookat", data.subtree_com[self._body]), dtype=float)
        camera.lookat[:] = lookat
        self._camera = camera
        self.width, self.height = width, height

    def render(self, out: np.ndarray | None = None) -> np.ndarray:
        """The current state as a (height, width, 3) uint8 image."""
        self._camera.lookat[:2] = self._data.subtree_com[self._body, :2]
        self._renderer.update_scene(self._data, camera=self._camera)
        return self._renderer.render(out=out)

    def close(self) -> None:
        """Free the GL context (under osmesa, exit is noisy otherwise)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclasses.dataclass
class Rollout:
    """One rendered episode.

    ``frames[0]`` shows the state after ``reset`` and ``frames[t]`` the state
    after step t, so there are ``length + 1`` frames.
    """

    frames: np.ndarray
    """uint8 array (T, H, W, 3)."""
    episode_return: float
    """Sum of the env's rewards over the episode."""
    length: int
    """Number of env steps."""
    env_id: str = ""
    seed: int = 0
    backend: str = ""
    seconds: float = 0.0
    """Wall time of the rollout: simulation, policy and rendering."""

    @property
    def fps(self) -> float:
        """Frames rendered per second of wall time."""
        return len(self.frames) / self.seconds if self.seconds > 0 else float("nan")


def rollout_frames(
    policy: Policy,
    env_id: str = "Hopper-v5",
    *,
    seed: int = 0,
    width: int = 480,
    height: int = 480,
    max_steps: int = 1000,
    quality: bool = False,
    backend: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> Rollout:
    """Run one episode of a deterministic ``policy`` (obs -> action) and film it.

    The episode ends when the env terminates or truncates (Hopper-v5: 1000
    steps), or after ``max_steps`` steps. ``backend`` is passed to
    ``select_backend``, ``env_kwargs`` to ``gymnasium.make``.
    """
    chosen = select_backend(backend)
    import gymnasium as gym

    start = time.perf_counter()
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        obs, _ = env.reset(seed=seed)
        # Pages of an np.empty buffer cost memory only once written, so the
        # unused tail of a short episode is free; beyond 1001 frames it grows.
        frames = np.empty((min(max_steps, 1000) + 1, height, width, 3), dtype=np.uint8)
        episode_return, length = 0.0, 0
        with OffscreenRenderer(env, width, height, quality=quality) as renderer:
            renderer.render(out=frames[0])
            while length < max_steps:
                action = np.asarray(policy(obs), dtype=env.action_space.dtype)
                obs, reward, terminated, truncated, _ = env.step(action)
                episode_return += float(reward)
                length += 1
                if length == len(frames):
                    frames = np.concatenate([frames, np.empty_like(frames)])
                renderer.render(out=frames[length])
                if terminated or truncated:
                    break
    finally:
        env.close()
    return Rollout(
        frames=frames[: length + 1],
        episode_return=episode_return,
        length=length,
        env_id=env_id,
        seed=seed,
        backend=chosen,
        seconds=time.perf_counter() - start,
    )


# --------------------------------------------------------------------------
# Files: mp4 and filmstrip
# --------------------------------------------------------------------------


def _temporary_sibling(path: Path) -> Path:
    # Same folder (so os.replace is atomic), same suffix (ffmpeg picks the
    # container from it), hidden so a half-written file is not mistaken.
    return path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")


def write_mp4(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: int = 50) -> Path:
    """Write uint8 RGB frames (an array (T, H, W, 3) or any iterable of
    (H, W, 3) frames) as an h264/yuv420p mp4 that browsers play.

    The file appears only when complete: it is written beside ``path`` under
    a temporary name and renamed. Odd widths or heights are rounded up to
    even by imageio (yuv420p needs even sizes).
    """
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_sibling(path)
    count, size = 0, None
    try:
        writer = imageio.get_writer(
            tmp,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],  # playable before fully loaded
        )
        # Not `with writer`: imageio's writer does not close on an exception,
        # and ffmpeg would then create the file after we removed it.
        try:
            for frame in frames:
                frame = np.asarray(frame)
                if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                    raise ValueError(
                        f"frame {count}: expected a uint8 (H, W, 3) image, got "
                        f"{frame.dtype} {frame.shape}"
                    )
                if size is None:
                    size = frame.shape
                elif frame.shape != size:
                    raise ValueError(f"frame {count} has shape {frame.shape}, frame 0 {size}")
                writer.append_data(frame)
                count += 1
        finally:
            writer.close()
        if count == 0:
            raise ValueError("no frames to write")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def filmstrip(
    frames: np.ndarray,
    n: int = 8,
    *,
    height: int | None = 160,
    gap: int = 4,
    steps: Iterable[int] | None = None,
) -> np.ndarray:
    """Evenly spaced frames side by side, each labelled with its step number.

    Picks ``n`` frames from first to last (fewer if there are fewer frames),
    scales each to ``height`` pixels (None keeps the size) and separates them
    by ``gap`` white pixels. The label is the frame index, which in a
    ``Rollout`` is the env step; ``steps`` overrides the labels' numbering
    (frame i is labelled ``steps[i]``). Returns a uint8 (h, w, 3) image.
    """
    from PIL import Image, ImageDraw, ImageFont

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"expected frames of shape (T, H, W, 3), got {frames.shape}")
    numbers = list(steps) if steps is not None else list(range(len(frames)))
    picks = np.unique(np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int))

    h, w = frames.shape[1:3]
    th = height or h
    tw = max(1, round(w * th / h))
    font_size = max(10, th // 9)
    try:
        font = ImageFont.load_default(size=font_size)
    except TypeError:  # Pillow < 10.1 has only the fixed bitmap font
        font = ImageFont.load_default()

    thumbs = []
    for i in picks:
        image = Image.fromarray(np.ascontiguousarray(frames[i].astype(np.uint8, copy=False)))
        if (tw, th) != (w, h):
            image = image.resize((tw, th), Image.Resampling.LANCZOS)
        draw = ImageDraw.Draw(image)
        label = f"t={numbers[i]}"
        left, top, right, bottom = draw.textbbox((0, 0), label, font=font)
        pad = max(2, font_size // 4)
        draw.rectangle((0, 0, right - left + 2 * pad, bottom - top + 2 * pad), fill=(0, 0, 0))
        draw.text((pad - left, pad - top), label, fill=(255, 255, 255), font=font)
        thumbs.append(np.asarray(image))

    strip = np.full((th, len(thumbs) * tw + (len(thumbs) - 1) * gap, 3), 255, dtype=np.uint8)
    for k, thumb in enumerate(thumbs):
        strip[:, k * (tw + gap) : k * (tw + gap) + tw] = thumb
    return strip


def _png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def save_filmstrip(frames: np.ndarray, path: str | os.PathLike, **kwargs: Any) -> Path:
    """Write ``filmstrip(frames, **kwargs)`` as a PNG (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_sibling(path)
    try:
        tmp.write_bytes(_png_bytes(filmstrip(frames, **kwargs)))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


# --------------------------------------------------------------------------
# Notebook display
# --------------------------------------------------------------------------


class RolloutVideo:
    """One notebook output: an HTML5 video for Jupyter and a PNG filmstrip
    for the PDF (nbconvert's LaTeX exporter skips ``text/html`` and takes
    ``image/png``). Make it the last expression of a cell, or ``display`` it.
    """

    def __init__(self, mp4: bytes, png: bytes, caption: str = "rollout") -> None:
        self.mp4, self.png, self.caption = mp4, png, caption

    def _repr_mimebundle_(self, include: Any = None, exclude: Any = None) -> dict[str, str]:
        video = base64.b64encode(self.mp4).decode("ascii")
        html = (
            '<video controls loop muted playsinline style="max-width:100%">'
            f'<source src="data:video/mp4;base64,{video}" type="video/mp4">'
            "Your browser cannot play this mp4.</video>"
        )
        return {
            "text/html": html,
            "image/png": base64.b64encode(self.png).decode("ascii"),
            "text/plain": f"<{self.caption}: mp4 of {len(self.mp4) / 1e6:.1f} MB and a filmstrip>",
        }


def show_rollout(rollout: Rollout, fps: int = 50, **filmstrip_kwargs: Any) -> RolloutVideo:
    """The notebook output of a ``Rollout``: its video and its filmstrip."""
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        mp4 = write_mp4(rollout.frames, Path(folder) / "rollout.mp4", fps=fps).read_bytes()
    png = _png_bytes(filmstrip(rollout.frames, **filmstrip_kwargs))
    caption = (
        f"{rollout.env_id or 'rollout'}, seed {rollout.seed}: return "
        f"{rollout.episode_return:.1f} over {rollout.length} steps"
    )
    return RolloutVideo(mp4, png, caption)


def video_display(mp4_path: str | os.PathLike, filmstrip_png: str | os.PathLike) -> RolloutVideo:
    """The notebook output of files written by ``render_run``."""
    return RolloutVideo(Path(mp4_path).read_bytes(), Path(filmstrip_png).read_bytes(), Path(mp4_path).name)


# --------------------------------------------------------------------------
# Trained agents
# --------------------------------------------------------------------------


def render_policy(
    policy: Policy,
    out: str | os.PathLike,
    env_id: str = "Hopper-v5",
    *,
    episodes: int = 1,
    seed: int = 0,
    width: int = 480,
    height: int = 480,
    fps: int = 50,
    backend: str | None = None,
    quality: bool = False,
    max_steps: int = 1000,
) -> list[dict[str, Any]]:
    """Film ``episodes`` episodes of ``policy`` (seeds ``seed``, ``seed + 1``, ...).

    Writes ``out`` (with several episodes, ``<stem>_ep{i}<suffix>`` instead)
    and ``<video stem>_filmstrip.png`` beside each video. Returns one dict per
    episode: episode, seed, return, length, frames, seconds (rollout plus
    encoding), fps (frames per second of that wall time), video, filmstrip,
    backend.
    """
    if episodes < 1:
        raise UsageError(f"episodes must be at least 1, got {episodes}")
    out = Path(out)
    results = []
    for i in range(episodes):
        start = time.perf_counter()
        rollout = rollout_frames(
            policy,
            env_id,
            seed=seed + i,
            width=width,
            height=height,
            max_steps=max_steps,
            quality=quality,
            backend=backend,
        )
        video = out if episodes == 1 else out.with_name(f"{out.stem}_ep{i}{out.suffix}")
        strip = video.with_name(f"{video.stem}_filmstrip.png")
        write_mp4(rollout.frames, video, fps=fps)
        save_filmstrip(rollout.frames, strip)
        seconds = time.perf_counter() - start
        results.append(
            {
                "episode": i,
                "seed": seed + i,
                "return": rollout.episode_return,
                "length": rollout.length,
                "frames": len(rollout.frames),
                "seconds": seconds,
                "fps": len(rollout.frames) / seconds,
                "video": str(video),
                "filmstrip": str(strip),
                "backend": rollout.backend,
            }
        )
        del rollout  # up to 0.7 GB of frames at 480x480
    return results


def render_run(
    run_dir: str | os.PathLike,
    out: str | os.PathLike,
    *,
    episodes: int = 1,
    seed: int = 0,
    width: int = 480,
    height: int = 480,
    fps: int = 50,
    backend: str | None = None,
    quality: bool = False,
    max_steps: int = 1000,
) -> list[dict[str, Any]]:
    """Film the trained agent saved in ``run_dir`` acting deterministically.

    Same files and result dicts as ``render_policy``; the env is the one the
    run was trained on.
    """
    select_backend(backend)  # before hw4lib's imports can reach mujoco
    from hw4lib import load_agent
    from hw4lib.runs import read_train_config

    env_id = read_train_config(run_dir).env_id
    agent = load_agent(run_dir)

    def policy(obs: np.ndarray) -> np.ndarray:
        return agent.act(obs, explore=False)

    return render_policy(
        policy,
        out,
        env_id,
        episodes=episodes,
        seed=seed,
        width=width,
        height=height,
        fps=fps,
        backend=backend,
        quality=quality,
        max_steps=max_steps,
    )
