"""``phirl label``: build a labelling session for one dataset and serve its page on 127.0.0.1."""

from __future__ import annotations

import os
import socket
import sys
import webbrowser
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from phirl_gym.data.annotate import DEFAULT_SEGMENTS
from phirl_gym.data.collect import check_output_path
from phirl_gym.errors import ConfigError
from phirl_gym.label.frames import DEFAULT_CAMERAS, default_cache_dir, use_osmesa_unless_set
from phirl_gym.label.store import check_annotator

if TYPE_CHECKING:
    from phirl_gym.label.frames import FrameRenderer
    from phirl_gym.label.server import LabelSession


def bind_local(port: int) -> socket.socket:
    """A listening socket on ``127.0.0.1:port`` (``0``: a free port), or a ConfigError saying why not."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(("127.0.0.1", int(port)))
    except OSError as exc:
        sock.close()
        raise ConfigError(f"--port: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc})") from None
    sock.listen(64)
    return sock


def serve(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    fraction: float | None = None,
    demos: Sequence[str] | None = None,
    segments: int = DEFAULT_SEGMENTS,
    annotator: str = "annotator",
    port: int = 0,
    run: str | os.PathLike[str] | None = None,
    seed: int = 0,
    cameras: Sequence[str] = DEFAULT_CAMERAS,
    cache_dir: str | os.PathLike[str] | None = None,
    open_browser: bool = True,
) -> None:
    """Serve the labelling page of ``dataset`` until interrupted; labels go to ``out``.

    Args:
        dataset: A robomimic HDF5 file with simulator states (``phirl collect``, ``phirl rollouts``).
        out: The annotation JSON (resumed when it exists).
        fraction: Share of demos to label, skill-balanced as in ``phirl annotate`` (default 0.1).
        demos: The demos to label instead of a fraction.
        segments: Equal segments per demo not yet labelled.
        annotator: The name the page starts with.
        port: Port on 127.0.0.1 (0: any free one).
        run: A ``phirl train`` run whose learned reward is drawn along each demo.
        seed: Seed of the fraction's pick.
        cameras: Lift cameras shown side by side.
        cache_dir: Frame cache (default :func:`~phirl_gym.label.frames.default_cache_dir`).
        open_browser: Open the page in the desktop's browser when there is one.

    Raises:
        ConfigError: Bad options or port; DatasetError / AnnotationError: unreadable inputs.
    """
    use_osmesa_unless_set()  # before anything imports mujoco
    from phirl_gym.data.robomimic import read_robomimic
    from phirl_gym.label.curves import RunCurves
    from phirl_gym.label.frames import FrameRenderer
    from phirl_gym.label.server import LabelSession
    from phirl_gym.label.store import LabelStore, choose_demos

    path, target = Path(dataset), Path(out)
    check_output_path(target)
    data = read_robomimic(path)
    chosen = choose_demos(data, fraction, demos, seed, path.name)
    store = LabelStore(path, data, target, chosen, segments)
    curves = None if run is None else RunCurves(Path(run), data)
    frames = FrameRenderer(path, data, tuple(cameras), Path(cache_dir) if cache_dir else default_cache_dir())
    session = LabelSession(store, frames, check_annotator(annotator, "--annotator"), curves)
    sock = _listen_when_ready(frames, port)
    url = f"http://127.0.0.1:{sock.getsockname()[1]}/"
    print(f"phirl label: {len(store.tasks)} demos of {path.name}, labels to {target}", flush=True)
    print(f"phirl label: open {url} (Ctrl+C stops)", flush=True)
    if open_browser and (os.environ.get("DISPLAY") or sys.platform in ("darwin", "win32")):
        webbrowser.open(url)
    _serve_until_stopped(session, sock)


def _listen_when_ready(frames: FrameRenderer, port: int) -> socket.socket:
    """Bind ``port``, then wait for the frame renderer to be ready; on failure close both and re-raise."""
    sock = bind_local(port)
    try:
        frames.wait_ready()  # a missing OpenGL backend or an unknown camera ends here, in one line
    except BaseException:
        frames.close()
        sock.close()
        raise
    return sock


def _serve_until_stopped(session: LabelSession, sock: socket.socket) -> None:
    """Serve the app of ``session`` on ``sock`` until interrupted; then close its renderer and the socket."""
    import uvicorn

    from phirl_gym.label.server import create_app

    app = create_app(session, sock.getsockname()[1])
    config = uvicorn.Config(app, log_level="warning", access_log=False)
    try:
        uvicorn.Server(config).run(sockets=[sock])
    finally:
        session.frames.close()
        sock.close()


__all__ = ["bind_local", "serve"]
