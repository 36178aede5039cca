"""The local web server of ``phirl label``: a FastAPI app over one dataset, bound to 127.0.0.1.

Routes (JSON unless noted): ``GET /`` the page; ``GET /api/session``; ``GET /api/demos/{demo}`` (its
boundaries, frame count and labels; queues its frames); ``GET /api/demos/{demo}/frames/{t}`` (an image);
``GET /api/demos/{demo}/curves`` (the ``--run`` reward along it); ``POST /api/demos/{demo}/labels`` with
``{"annotator": name, "values": [one per boundary]}``; ``GET /api/agreement``. Everything posted is
validated before anything is written; a refusal is a 400 whose ``detail`` is a one-line message.

Only the named dataset's demos are served: demo names are looked up among the session's, frames come from
the renderer, the page from the package's ``static`` folder. Requests whose ``Host`` is not the served
address, or whose ``Origin`` (sent by browsers on cross-site requests) is another site, are refused, so
another web page cannot read or write through the server.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.middleware.base import BaseHTTPMiddleware, RequestResponseEndpoint

from phirl_gym.errors import PhirlError
from phirl_gym.label.curves import RunCurves
from phirl_gym.label.frames import FrameRenderer
from phirl_gym.label.store import LabelStore, LabelTask

STATIC_DIR = Path(__file__).with_name("static")
#: Frames of a dataset never change while its file is unchanged (the cache key changes with it).
_FRAME_CACHE_CONTROL = "private, max-age=86400, immutable"


@dataclass
class LabelSession:
    """Everything one ``phirl label`` server serves."""

    store: LabelStore
    frames: FrameRenderer
    annotator: str
    curves: RunCurves | None = None


class LocalOnly(BaseHTTPMiddleware):
    """Refuse requests whose ``Host`` is not the served address or whose ``Origin`` is another site."""

    def __init__(self, app: Any, port: int) -> None:
        super().__init__(app)
        self.hosts = {f"127.0.0.1:{port}", f"localhost:{port}"}
        self.origins = {f"http://{host}" for host in self.hosts}

    async def dispatch(self, request: Request, call_next: RequestResponseEndpoint) -> Response:
        """Pass local requests on; answer the others with 403."""
        host, origin = request.headers.get("host"), request.headers.get("origin")
        if host not in self.hosts:
            return JSONResponse(
                {"detail": f"host {host!r} refused: this server answers only {sorted(self.hosts)}"}, 403
            )
        if origin is not None and origin not in self.origins:
            return JSONResponse({"detail": f"origin {origin!r} refused"}, 403)
        return await call_next(request)


def create_app(session: LabelSession, port: int) -> FastAPI:
    """The labelling app of ``session``, accepting requests addressed to ``127.0.0.1:port``."""
    app = FastAPI(title="phirl label", docs_url=None, redoc_url=None, openapi_url=None)
    app.add_middleware(LocalOnly, port=port)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.exception_handler(PhirlError)
    async def refused(_: Request, exc: PhirlError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, 400)

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html")

    app.include_router(_demo_routes(session), prefix="/api")
    return app


def _demo_routes(session: LabelSession) -> APIRouter:
    """The ``/api`` routes: the session, each demo (its labels, frames, curves), saving, agreement."""
    router = APIRouter()
    _add_view_routes(router, session)
    _add_label_routes(router, session)
    return router


def _task(store: LabelStore, demo: str) -> LabelTask:
    """The labelling task of ``demo``; a 404 when it is not one of the session's demos."""
    if demo not in store.tasks:
        raise HTTPException(404, f"demo {demo!r} is not one of this session's demos")
    return store.tasks[demo]


def _add_view_routes(router: APIRouter, session: LabelSession) -> None:
    """Add the read-only routes: the session, and each demo's boundaries and labels, frames and curves."""
    store, frames = session.store, session.frames

    @router.get("/session")
    def describe() -> dict[str, Any]:
        return {
            "dataset": store.dataset_path.name,
            "out": str(store.out),
            "annotator": session.annotator,
            "has_run": session.curves is not None,
            "caption": frames.caption,
            "demos": store.summary(),
        }

    @router.get("/demos/{demo}")
    def demo_info(demo: str) -> dict[str, Any]:
        boundaries = list(_task(store, demo).boundaries)
        frames.prefetch(demo)
        return {
            "demo": demo,
            "boundaries": boundaries,
            "n_frames": frames.n_frames(demo),
            "labels": store.labels(demo),
        }

    @router.get("/demos/{demo}/frames/{t}")
    def frame(demo: str, t: int) -> Response:
        _task(store, demo)
        data = frames.frame(demo, t)
        return Response(data, media_type=frames.media_type, headers={"Cache-Control": _FRAME_CACHE_CONTROL})

    @router.get("/demos/{demo}/curves")
    def curves(demo: str) -> dict[str, Any]:
        _task(store, demo)
        if session.curves is None:
            raise HTTPException(404, "no --run given")
        return session.curves.along(demo)


def _add_label_routes(router: APIRouter, session: LabelSession) -> None:
    """Add the routes that save a demo's labels and report the annotators' agreement."""
    store = session.store

    @router.post("/demos/{demo}/labels")
    async def save(demo: str, request: Request) -> dict[str, Any]:
        _task(store, demo)
        try:
            body = json.loads(await request.body())
        except ValueError as exc:
            raise HTTPException(400, f"body: not JSON ({exc})") from None
        if not isinstance(body, dict) or set(body) != {"annotator", "values"}:
            raise HTTPException(400, 'body: expected {"annotator": name, "values": [one per boundary]}')
        ann = store.save(demo, body["annotator"], body["values"])
        print(f"phirl label: saved {demo} by {body['annotator']} to {store.out}", flush=True)
        return {"demo": demo, "labelled_by": ann.annotator_ids, "progress": ann.progress().tolist()}

    @router.get("/agreement")
    def agreement() -> list[dict[str, Any]]:
        return store.agreement()


__all__ = ["STATIC_DIR", "LabelSession", "LocalOnly", "create_app"]
