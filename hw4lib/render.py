"""Videos of a trained run's policy, offscreen, on any Linux box: no display and no GPU.

MuJoCo binds its OpenGL backend when ``mujoco`` is first imported (``MUJOCO_GL``), so ``select_backend``
picks EGL or OSMesa (Mesa's llvmpipe, on the CPU) before anything imports it; nothing here imports mujoco
at import time. Frames are gymnasium's own ``rgb_array`` rendering from the model's ``track`` camera
(Hopper's follows the centre of mass), without shadows, reflections and multisampling unless ``quality``
(on llvmpipe they cost most of a frame), and only those the video shows: one every k env steps, so that
it plays in the episode's own time. ``video_display`` makes one notebook output of the mp4 and the
filmstrip PNG: nbconvert's LaTeX exporter skips the ``text/html`` video and takes the ``image/png``.
"""

from __future__ import annotations

import base64
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .envs import is_mujoco, make_env
from .errors import UsageError, UserFacingError
from .rollout import deterministic, evaluation_seeds, numerics, run_episode
from .runs import RunFolder, load_agent

BACKENDS = ("egl", "osmesa")  # in the order select_backend tries them
DEBIAN_PACKAGES = {  # libgl1-mesa-dri is not a dependency of libegl-mesa0, so it is named
    "egl": ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libopengl0"),
    "osmesa": ("libosmesa6",),
}


class RenderBackendError(UserFacingError):
    """No offscreen OpenGL backend can be used; the message says what to install."""


# ---- choosing the backend ------------------------------------------------------
# A fresh interpreter makes and frees the GL context as gymnasium's renderer will, so a backend that
# fails (or half-loads GL libraries) leaves nothing behind here. About 0.25 s, once per backend.
_PROBE = "import mujoco; context = mujoco.GLContext(16, 16); context.make_current(); context.free()"
_PROBED: dict[str, str | None] = {}


def probe_backend(name: str, *, timeout: float = 120.0) -> str | None:
    """None if backend ``name`` can render here, else a one-line reason (cached per process)."""
    if name not in BACKENDS:
        raise UsageError(f"unknown backend {name!r}; expected one of {BACKENDS}")
    if name not in _PROBED:
        env = dict(os.environ, MUJOCO_GL=name, PYOPENGL_PLATFORM=name)
        try:
            proc = subprocess.run([sys.executable, "-I", "-c", _PROBE], env=env, capture_output=True, text=True,
                                  timeout=timeout)
            lines = proc.stderr.strip().splitlines()
            reason = lines[-1] if lines else f"probe exited with status {proc.returncode}"
            # mujoco wraps the real reason: "Failed to import OpenGL backend (MUJOCO_GL='egl'): <it>. Ensure ..."
            if "OpenGL backend" in reason and "): " in reason:
                reason = reason.split("): ", 1)[1].split(". Ensure that", 1)[0]
            _PROBED[name] = None if proc.returncode == 0 else reason if len(reason) <= 160 else reason[:157] + "..."
        except subprocess.TimeoutExpired:
            _PROBED[name] = f"probe took longer than {timeout:.0f} s"
    return _PROBED[name]


def _mujoco_bound_backend() -> str | None:
    """The backend an already imported mujoco bound; None if mujoco is not imported."""
    mujoco = sys.modules.get("mujoco")
    if mujoco is None:
        return None
    module = getattr(getattr(mujoco, "GLContext", None), "__module__", "") or ""
    return next((n for n in ("egl", "osmesa", "glfw", "cgl", "wgl") if module.startswith(f"mujoco.{n}")), "none")


def select_backend(preferred: str | None = None) -> str:
    """Choose the offscreen backend, ``preferred`` (the CLI's ``--backend``) over ``MUJOCO_GL`` over
    EGL-then-OSMesa, and set ``MUJOCO_GL`` and ``PYOPENGL_PLATFORM`` for it. Call it before anything
    imports mujoco. Returns "egl" or "osmesa"; ``RenderBackendError`` (one line naming the Debian
    packages) when none works, or when mujoco was already imported with another backend."""
    requested = (preferred or os.environ.get("MUJOCO_GL", "")).strip().lower() or None
    if requested is not None and requested not in BACKENDS:
        raise RenderBackendError(f"MUJOCO_GL={requested!r} cannot render without a display; use 'egl' or "
                                 "'osmesa', or leave MUJOCO_GL unset to pick one")
    bound = _mujoco_bound_backend()
    if bound is not None:
        if bound in BACKENDS and requested in (None, bound):
            return _set_environment(bound)
        how = {"glfw": "MUJOCO_GL unset (glfw, which needs a display)", "none": "no working GL backend"}
        raise RenderBackendError(
            f"mujoco was already imported with {how.get(bound, f'MUJOCO_GL={bound}')}, so it cannot render with "
            f"{requested or 'egl/osmesa'}; call hw4lib.render.select_backend() (or set MUJOCO_GL="
            f"{requested or 'egl'}) before anything imports mujoco or makes a MuJoCo env")
    candidates = (requested,) if requested else BACKENDS
    reasons = {}
    for name in candidates:
        if (reasons.setdefault(name, probe_backend(name))) is None:
            return _set_environment(name)
    hint = "install the Debian packages: " + " or ".join(
        f"apt-get install {' '.join(DEBIAN_PACKAGES[n])} ({'EGL' if n == 'egl' else 'OSMesa'})" for n in candidates)
    if requested is None:
        what = "no offscreen OpenGL backend works here"
    elif preferred:
        what, hint = f"the {requested} backend does not work here", hint + ", or choose the other backend"
    else:
        what, hint = f"MUJOCO_GL={requested} does not work here", hint + ", or unset MUJOCO_GL to try the other backend"
    raise RenderBackendError(f"{what} ({'; '.join(f'{n}: {r}' for n, r in reasons.items())}); {hint}")


def _set_environment(name: str) -> str:
    platform = os.environ.get("PYOPENGL_PLATFORM")
    if "OpenGL.platform" in sys.modules and platform != name:
        raise RenderBackendError(f"PyOpenGL was already imported with PYOPENGL_PLATFORM={platform or 'unset'}, "
                                 f"so MuJoCo cannot render with {name}; choose the backend before importing OpenGL")
    os.environ["MUJOCO_GL"] = os.environ["PYOPENGL_PLATFORM"] = name
    return name


# ---- files: mp4 and filmstrip -----------------------------------------------------
def _write_atomically(path: Path, write) -> Path:
    """``write(tmp)`` to a hidden sibling with the same suffix (ffmpeg picks the container from it), then
    rename it: a half-written file never appears under ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_mp4(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float) -> Path:
    """uint8 RGB frames (H, W, 3) as an h264/yuv420p mp4 that browsers play, written atomically."""
    import imageio.v2 as imageio

    frames = [np.asarray(f) for f in frames]
    if not frames or any(f.dtype != np.uint8 or f.ndim != 3 or f.shape != frames[0].shape for f in frames):
        raise ValueError("write_mp4 needs one or more uint8 (H, W, 3) frames of one size")

    def write(tmp: Path) -> None:
        writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                                    macro_block_size=2, ffmpeg_log_level="error",
                                    output_params=["-movflags", "+faststart"])  # plays before fully loaded
        try:  # not `with`: imageio's writer does not close on an exception
            for frame in frames:
                writer.append_data(frame)
        finally:
            writer.close()

    return _write_atomically(Path(path), write)


def filmstrip(frames: Sequence[np.ndarray], steps: Sequence[int], n: int = 8, height: int = 160,
              gap: int = 4) -> np.ndarray:
    """``n`` evenly spaced frames side by side, scaled to ``height`` pixels, each labelled with its env
    step (frame i shows step ``steps[i]``), ``gap`` white pixels apart. A uint8 (h, w, 3) image."""
    from PIL import Image, ImageDraw, ImageFont

    picks = np.unique(np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int))
    h, w = frames[0].shape[:2]
    width = max(1, round(w * height / h))
    font = ImageFont.load_default(size=max(10, height // 9))
    strip = np.full((height, len(picks) * (width + gap) - gap, 3), 255, dtype=np.uint8)
    for k, i in enumerate(picks):
        image = Image.fromarray(np.ascontiguousarray(frames[i])).resize((width, height), Image.Resampling.LANCZOS)
        draw, pad = ImageDraw.Draw(image), max(2, height // 36)
        left, top, right, bottom = draw.textbbox((0, 0), f"t={steps[i]}", font=font)
        draw.rectangle((0, 0, right - left + 2 * pad, bottom - top + 2 * pad), fill=(0, 0, 0))
        draw.text((pad - left, pad - top), f"t={steps[i]}", fill=(255, 255, 255), font=font)
        strip[:, k * (width + gap): k * (width + gap) + width] = np.asarray(image)
    return strip


# ---- a trained run on film ------------------------------------------------------------
def _film_env(env_id: str, width: int, height: int, quality: bool):
    """The env with gymnasium's offscreen renderer, its GL context made (shadows, reflections and
    multisampling off unless ``quality``) and the ``track`` camera chosen when the model has one."""
    import mujoco  # only once select_backend has set MUJOCO_GL: mujoco reads it when imported

    env = make_env(env_id, render_mode="rgb_array", width=width, height=height)
    base = env.unwrapped
    if (camera := mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_CAMERA, "track")) >= 0:
        base.mujoco_renderer.camera_id = camera  # gymnasium's default is a free camera the hopper leaves
    if not quality:
        base.model.vis.quality.offsamples = 0  # read when the GL context is made, at the first frame
    env.reset(seed=0)
    env.render()
    if not quality:
        flags = base.mujoco_renderer.viewer.scn.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return env


def render_run(run_dir: str | os.PathLike, out: str | os.PathLike, *, episodes: int = 1, seed: int | None = None,
               width: int = 480, height: int = 480, fps: float = 25.0, backend: str | None = None,
               quality: bool = False) -> list[dict[str, Any]]:
    """Film the trained agent of ``run_dir`` acting deterministically, μ(s; θ), under the run's numerics.

    The episodes start from the run's evaluation start states (so the first one is the first episode
    of its last evaluation, same return), or from ``seed``, ``seed + 1``, ... One frame every k env
    steps, k = round(1 / (fps dt)), and the video runs at 1 / (k dt) frames/s: real time. Writes
    ``out`` (several episodes: ``<stem>_ep<i><suffix>``) and ``<stem>_filmstrip.png`` beside each;
    returns one dict per episode (seed, return, length, frames, fps, seconds, video, filmstrip, backend)."""
    if episodes < 1 or fps <= 0:
        raise UsageError(f"episodes and fps must be positive, got {episodes} and {fps}")
    cfg = RunFolder(run_dir).train_config()
    if not is_mujoco(cfg.env_id):  # before the backend: the more useful line on a machine without GL
        raise UsageError(f"{cfg.env_id} is not a MuJoCo env; only MuJoCo envs can be rendered here")
    chosen = select_backend(backend)  # before anything below imports mujoco
    from PIL import Image

    agent, out = load_agent(run_dir), Path(out)
    seeds = evaluation_seeds(cfg.seed, episodes) if seed is None else [seed + i for i in range(episodes)]
    env = _film_env(cfg.env_id, width, height, quality)
    results = []
    try:
        dt = env.unwrapped.dt
        every = max(1, round(1 / (fps * dt)))
        for i, start_seed in enumerate(seeds):
            start = time.perf_counter()
            with numerics(cfg):
                episode = run_episode(env, deterministic(agent), start_seed, frame_every=every)
            video = out if episodes == 1 else out.with_name(f"{out.stem}_ep{i}{out.suffix}")
            strip = video.with_name(f"{video.stem}_filmstrip.png")
            write_mp4(episode.frames, video, fps=1 / (every * dt))
            steps = [every * j for j in range(len(episode.frames))]
            image = Image.fromarray(filmstrip(episode.frames, steps))
            _write_atomically(strip, lambda tmp: image.save(tmp, optimize=True))
            seconds = time.perf_counter() - start
            results.append({"seed": start_seed, "return": episode.episode_return, "length": episode.length,
                            "frames": len(episode.frames), "fps": 1 / (every * dt), "seconds": seconds,
                            "video": str(video), "filmstrip": str(strip), "backend": chosen})
    finally:
        env.close()
    return results


class RolloutVideo:
    """One notebook output: an HTML5 video for Jupyter, the filmstrip PNG for the PDF."""

    def __init__(self, mp4: bytes, png: bytes, caption: str = "rollout") -> None:
        self.mp4, self.png, self.caption = mp4, png, caption

    def _repr_mimebundle_(self, include: Any = None, exclude: Any = None) -> dict[str, str]:
        video = base64.b64encode(self.mp4).decode("ascii")
        return {"text/html": '<video controls loop muted playsinline style="max-width:100%">'
                             f'<source src="data:video/mp4;base64,{video}" type="video/mp4">'
                             "Your browser cannot play this mp4.</video>",
                "image/png": base64.b64encode(self.png).decode("ascii"),
                "text/plain": f"<{self.caption}: mp4 of {len(self.mp4) / 1e6:.1f} MB and a filmstrip>"}


def video_display(result: dict[str, Any]) -> RolloutVideo:
    """The notebook output of one episode ``render_run`` wrote."""
    return RolloutVideo(Path(result["video"]).read_bytes(), Path(result["filmstrip"]).read_bytes(),
                        Path(result["video"]).name)
