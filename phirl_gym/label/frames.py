"""The frames a person looks at while labelling: each demo state replayed in the simulator and rendered.

A :class:`FrameRenderer` owns one env rebuilt from the dataset's ``env_args`` and renders state ``t`` of a
demo by restoring it (``env.unwrapped.set_state``): robosuite Lift through MuJoCo's offscreen renderer
(one view per camera, side by side), PointLift through its drawn top and side view. OpenGL contexts belong
to the thread that made them, so a single worker thread builds the env and renders every frame; requests
wait for theirs, and :meth:`FrameRenderer.prefetch` queues a whole demo behind them. Frames are encoded
once (JPEG for Lift, PNG for PointLift) and kept in memory and in a cache folder, keyed by the dataset
file's identity, so reopening a dataset shows its frames at once.
"""

from __future__ import annotations

import ctypes.util
import hashlib
import io
import itertools
import os
import queue
import threading
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np

from phirl_gym.data._atomic import write_atomic
from phirl_gym.data.annotate import make_env_from_args, read_final_states, replay_keys, restore_states
from phirl_gym.data.robomimic import RobomimicDataset
from phirl_gym.errors import ConfigError, PhirlError

#: Lift cameras shown side by side unless asked otherwise: the close view of the table, the whole robot.
DEFAULT_CAMERAS: tuple[str, ...] = ("agentview", "frontview")
_URGENT, _PREFETCH = 0, 1


def use_osmesa_unless_set() -> None:
    """Choose MuJoCo's OSMesa backend when no backend is set and Debian's ``libosmesa6`` is installed.

    MuJoCo's EGL backend fails on machines without a GPU; OSMesa renders in software anywhere. Must run
    before mujoco is imported (it reads ``MUJOCO_GL`` then); a user's own ``MUJOCO_GL=egl`` is kept.
    """
    if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/phirl_gym/frames`` (``~/.cache/phirl_gym/frames`` without it)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "phirl_gym" / "frames"


def dataset_key(path: Path, cameras: tuple[str, ...]) -> str:
    """A cache key that changes when the file (path, size, modification time) or the cameras change."""
    stat = path.stat()
    ident = f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{','.join(cameras)}"
    return hashlib.sha256(ident.encode()).hexdigest()[:20]


class FrameRenderer:
    """Renders and caches the frames of a dataset's demos (see the module docstring).

    Args:
        path: The dataset file (robomimic HDF5 with simulator states).
        dataset: The dataset, read from ``path``.
        cameras: Lift cameras, shown side by side (ignored by envs with one drawn view).
        cache_dir: Folder of the frame cache (a subfolder per dataset); None keeps frames in memory only.
    """

    def __init__(
        self,
        path: Path,
        dataset: RobomimicDataset,
        cameras: tuple[str, ...] = DEFAULT_CAMERAS,
        cache_dir: Path | None = None,
    ) -> None:
        self.path, self.dataset, self.cameras = path, dataset, tuple(cameras)
        self.is_lift = dataset.env_args.get("env_name") == "Lift"
        self.media_type = "image/jpeg" if self.is_lift else "image/png"
        self._disk = None if cache_dir is None else cache_dir / dataset_key(path, self.cameras)
        self._memory: dict[tuple[str, int], bytes] = {}
        self._final_states = read_final_states(path, dataset.names)
        self._queue: queue.PriorityQueue[tuple[int, int, str, int, Future[bytes] | None]] = (
            queue.PriorityQueue()
        )
        self._order = itertools.count()
        self._keys: list[str] = []
        self._ready: Future[None] = Future()
        self._thread = threading.Thread(target=self._work, name="phirl-frames", daemon=True)
        self._thread.start()

    @property
    def caption(self) -> str:
        """What the frames show, for the page."""
        if self.is_lift:
            return "cameras, left to right: " + ", ".join(self.cameras)
        return (
            "left: top view (x right, y up); right: side view (x right, height up). Block red, green once "
            "lifted high enough; gripper blue, dark when closed"
        )

    def n_frames(self, demo: str) -> int:
        """States of ``demo`` that can be shown: ``N + 1`` with a stored final state, else ``N``."""
        n = self.dataset.demo(demo).num_samples
        return n + 1 if demo in self._final_states else n

    def wait_ready(self, timeout: float | None = None) -> None:
        """Block until the env is built; re-raises why it could not be (e.g. no OpenGL backend)."""
        self._ready.result(timeout)

    def frame(self, demo: str, t: int, timeout: float = 120.0) -> bytes:
        """The encoded frame of state ``t`` of ``demo``, rendered now unless cached.

        Raises:
            ConfigError: ``t`` outside the demo's frames.
            PhirlError: Rendering failed (the message says why).
        """
        if not 0 <= t < self.n_frames(demo):
            raise ConfigError(
                f"{self.path.name}: data/{demo}: frame {t} outside 0 .. {self.n_frames(demo) - 1}"
            )
        cached = self._cached(demo, t)
        if cached is not None:
            return cached
        future: Future[bytes] = Future()
        self._queue.put((_URGENT, next(self._order), demo, t, future))
        return future.result(timeout)

    def prefetch(self, demo: str) -> None:
        """Queue every frame of ``demo`` behind the requests (cached ones are skipped when reached)."""
        for t in range(self.n_frames(demo)):
            self._queue.put((_PREFETCH, next(self._order), demo, t, None))

    def close(self) -> None:
        """Stop the worker after the frame it is rendering."""
        self._queue.put((-1, -1, "", -1, None))

    def _cached(self, demo: str, t: int) -> bytes | None:
        data = self._memory.get((demo, t))
        if data is None and self._disk is not None:
            file = self._disk / demo / f"{t}"
            if file.exists():
                data = self._memory[(demo, t)] = file.read_bytes()
        return data

    def _work(self) -> None:
        try:
            env = make_env_from_args(self.dataset.env_args, self.path.name, render_mode="rgb_array")
            self._keys = replay_keys(env, self.dataset, self.path.name)
            for camera in self.cameras if self.is_lift else ():
                env.unwrapped.render_view(camera)  # checks the camera and warms the renderer
        except Exception as exc:
            self._ready.set_exception(_render_error(self.path, exc))
            self._fail_all()
            return
        self._ready.set_result(None)
        try:
            while True:
                priority, _, demo, t, future = self._queue.get()
                if priority < 0:
                    return
                try:
                    data = self._cached(demo, t) or self._render(env, demo, t)
                except Exception as exc:
                    if future is not None:
                        future.set_exception(_render_error(self.path, exc))
                    continue
                if future is not None:
                    future.set_result(data)
        finally:
            env.close()

    def _fail_all(self) -> None:
        """Answer every request with the build error, for as long as the server runs."""
        while True:
            priority, _, _, _, future = self._queue.get()
            if priority < 0:
                return
            if future is not None:
                future.set_exception(self._ready.exception() or PhirlError("no renderer"))

    def _render(self, env: Any, demo: str, t: int) -> bytes:
        final = self._final_states.get(demo)
        for _ in restore_states(env, self.dataset.demo(demo), [t], final, self._keys, self.path.name):
            pass  # the env now holds state t, checked against its stored observation
        if self.is_lift:
            image = np.concatenate([env.unwrapped.render_view(c) for c in self.cameras], axis=1)
        else:
            image = env.render()
        data = _encode(image, "JPEG" if self.is_lift else "PNG")
        self._memory[(demo, t)] = data
        if self._disk is not None:
            file = self._disk / demo / f"{t}"
            file.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(file, data)
        return data


def _encode(image: np.ndarray, kind: str) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(buffer, format=kind, quality=88)
    return buffer.getvalue()


def _render_error(path: Path, exc: Exception) -> PhirlError:
    if isinstance(exc, PhirlError):
        return exc
    hint = ""
    if "gl" in type(exc).__name__.lower() or "GL" in str(exc) or "mesa" in str(exc).lower():
        hint = (
            " (Lift frames need OpenGL: install Debian's libosmesa6, or set MUJOCO_GL=egl on a GPU machine)"
        )
    return PhirlError(f"{path.name}: frames: rendering failed: {type(exc).__name__}: {exc}{hint}")


__all__ = ["DEFAULT_CAMERAS", "FrameRenderer", "dataset_key", "default_cache_dir", "use_osmesa_unless_set"]
