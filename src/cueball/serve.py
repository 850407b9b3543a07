"""``cueball serve``: a local web page to play with the models (FastAPI, served by uvicorn).

A person picks a world, drags a push from a ball, and sees the simulator's truth beside what each
chosen predictor imagines (with the glimpses the OC model sees and the position error per frame);
clicks a target or a ball and asks the planner; browses a ``reproduce`` / ``demo`` folder. The
page is static (``cueball/web``); everything it shows comes from the JSON API below
(docs/serve.md), which is usable on its own:

    GET  /api/info          predictors, families, limits
    POST /api/world         sample a world (family, balls, seed) with its table picture
    POST /api/simulate      the true rollout of a world under its own forces
    POST /api/imagine       a push: the true rollout and each predictor's imagination
    POST /api/glimpses      the images a learned model sees at one frame
    POST /api/plan          CMA-ES over imagined pushes (reach / bank / intercept / pot), scored
    POST /api/timing        the page reports what it measured (logged)
    GET  /results/...       the --results folder: its markdown as HTML, its files

Bad requests get a 4xx with ``{"error": "one line"}``. Work per request is bounded by
:class:`~cueball.service.Limits`; the heavy endpoints run on a small pool of their own, so a
queue of long requests never blocks the page, the world sampler or the results view.

This module is the web layer only: the request bodies, the routes, the HTTP error mapping and
uvicorn. The predictors, the validation and the work behind each endpoint are
:mod:`cueball.service`'s, which imports no web framework.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from fastapi import Request
from pydantic import BaseModel, ConfigDict

from cueball import service
from cueball.service import DEFAULT_MODELS, BadRequest, Limits, Predictors
from cueball.tasks import TASKS

if TYPE_CHECKING:
    from fastapi import FastAPI
    from starlette.types import ASGIApp, Receive, Scope, Send

__all__ = ["Body", "BodyLimit", "create_app", "GlimpsesIn", "HostCheck", "ImagineIn",
           "LOOPBACK_NAMES", "MAX_BODY_BYTES", "PlanIn", "SAFE_HEADERS", "serve", "ServeConfig",
           "SimulateIn", "TimingIn", "WEB", "WorldIn"]

log = logging.getLogger("cueball.serve")

WEB = Path(__file__).with_name("web")
SAFE_HEADERS = {"Content-Security-Policy": service.RESULTS_CSP,
                "X-Content-Type-Options": "nosniff"}
"""Headers of every results response (files from a folder, not from cueball)."""
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]", "::1")
"""The Host headers a loopback server answers besides its own address."""


@dataclass(frozen=True)
class ServeConfig:
    """One server; ``models`` are checkpoint specs (``shipped:NAME`` or paths)."""

    host: str = "127.0.0.1"
    port: int = 8000
    models: tuple[str, ...] = DEFAULT_MODELS
    results: str | None = None
    device: str = "cpu"
    workers: int = 2
    """Threads for the heavy endpoints (simulate, imagine, glimpses, plan)."""
    limits: Limits = field(default_factory=Limits)

    def __post_init__(self) -> None:
        if not 0 < int(self.port) < 65536:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if int(self.workers) < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        service.check_host(self.host)
        if self.results is not None and not Path(self.results).is_dir():
            raise ValueError(f"--results {self.results} is not a folder")


# -- request bodies (JSON; unknown fields are refused) -------------------------------------------
class Body(BaseModel):
    """Strict: ``true`` or ``"100"`` is not a number (nor an index, a seed, a frame count)."""

    model_config = ConfigDict(extra="forbid", strict=True)


class WorldIn(Body):
    family: str = "rect"
    balls: int = 1
    seed: int | None = None


class SimulateIn(Body):
    world: dict
    frames: int = 60


class ImagineIn(Body):
    world: dict
    ball: int = 0
    force: list[float]
    frames: int = 60
    models: list[str] = ["cv"]


class GlimpsesIn(Body):
    world: dict
    model: str
    positions: list[list[list[float]]]


class PlanIn(Body):
    world: dict
    task: Literal[tuple(TASKS)] = "reach"
    ball: int = 0
    target: list[float] | None = None
    target_ball: int | None = None
    model: str = "cv"
    seed: int = 0


class TimingIn(Body):
    first_picture_ms: float | None = None
    push_shown_ms: float | None = None


MAX_BODY_BYTES = 2 << 20
"""The largest request body taken (a 64-ball world on a 256-vertex table is ~30 KB)."""


def _url_host(host: str) -> str:
    """``host`` as a URL and a ``Host`` header spell it (an IPv6 address in brackets)."""
    return f"[{host}]" if ":" in host else host


async def _json_error(send: Send, status: int, message: str) -> None:
    body = json.dumps({"error": message}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


class HostCheck:
    """ASGI middleware of a loopback server: a request whose ``Host`` header (its port aside)
    is not one of ``allowed`` gets the documented JSON 400 (DNS rebinding)."""

    def __init__(self, app: ASGIApp, allowed: set[str]) -> None:
        self.app, self.allowed = app, {h.lower() for h in allowed}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket"):
            host = dict(scope["headers"]).get(b"host", b"").decode("latin-1").lower()
            if host.startswith("["):  # [::1]:8000
                name = host[: host.find("]") + 1] if "]" in host else host
            else:  # localhost:8000, or a bare IPv6 address
                name = host.split(":", 1)[0] if host.count(":") == 1 else host
            if name not in self.allowed:
                if scope["type"] == "http":
                    await _json_error(send, 400, "unknown Host header: this server answers "
                                                 "loopback names only")
                return
        await self.app(scope, receive, send)


class BodyLimit:
    """ASGI middleware: a body declared over :data:`MAX_BODY_BYTES`, or sent without a
    ``Content-Length``, is answered 413 / 411 before a byte of it is read or parsed."""

    def __init__(self, app: ASGIApp, limit: int = MAX_BODY_BYTES) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] in ("POST", "PUT", "PATCH"):
            headers = dict(scope["headers"])
            length = headers.get(b"content-length")
            status, message = None, ""
            if length is None:
                if headers.get(b"transfer-encoding"):
                    status, message = 411, "a request body needs a Content-Length"
            elif not length.isdigit() or int(length) > self.limit:
                status = 413
                message = f"request body over {self.limit >> 20} MB"
            if status is not None:
                await _json_error(send, status, message)
                return
        await self.app(scope, receive, send)


# -- the app -------------------------------------------------------------------------------------
def create_app(cfg: ServeConfig, preds: Predictors | None = None) -> FastAPI:
    """The ASGI app (FastAPI) of ``cfg``; ``preds`` reuses loaded predictors (tests)."""
    from fastapi import FastAPI
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
    from fastapi.staticfiles import StaticFiles
    from starlette.exceptions import HTTPException

    preds = preds or Predictors(cfg.models, cfg.device)
    limits = cfg.limits
    pool = ThreadPoolExecutor(max_workers=cfg.workers, thread_name_prefix="cueball-serve")
    pending = {"n": 0}
    timings: deque = deque(maxlen=1000)
    app = FastAPI(title="cueball", docs_url=None, redoc_url=None,  # no CDN-served docs UI
                  openapi_url="/api/openapi.json")
    if service.is_loopback(cfg.host):  # it answers only loopback names (DNS rebinding)
        app.add_middleware(HostCheck, allowed={_url_host(cfg.host), cfg.host, *LOOPBACK_NAMES,
                                               "testserver"})
    app.add_middleware(BodyLimit)
    app.state.predictors, app.state.timings, app.state.config = preds, timings, cfg

    def error(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message.splitlines()[0] if message else "error"},
                            status_code=status)

    @app.exception_handler(BadRequest)
    async def _bad(_request: Request, exc: BadRequest):
        return error(exc.status, str(exc))

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError):
        first = exc.errors()[0] if exc.errors() else {}
        if first.get("type") == "json_invalid":
            return error(400, "malformed JSON body")
        where = ".".join(str(p) for p in first.get("loc", ()) if p != "body")
        return error(400, f"{where or 'body'}: {first.get('msg', 'invalid request')}")

    @app.exception_handler(HTTPException)
    async def _http(_request: Request, exc: HTTPException):
        return error(exc.status_code, str(exc.detail))

    @app.exception_handler(Exception)
    async def _other(_request: Request, exc: Exception):  # still JSON, still one line
        log.exception("request failed")
        return error(500, f"internal error: {type(exc).__name__}: {exc}")

    live: set[service.Cancel] = set()  # the cancel flags of the work queued or running

    def stop() -> None:
        """Shutting down: drop the queued work, stop the running work between generations."""
        for c in list(live):
            c.set()
        pool.shutdown(wait=False, cancel_futures=True)

    async def watch(request: Request, cancel: service.Cancel) -> None:
        """Set ``cancel`` when the client disconnects (polled while its work waits or runs)."""
        while not cancel.event.is_set():
            if await request.is_disconnected():
                cancel.set()
                return
            await asyncio.sleep(0.2)

    async def heavy(what: str, fn, *args, request: Request | None = None,
                    cancellable: bool = False):
        """Run ``fn(*args)`` on the heavy pool (bounded queue), logging its time. The work is
        dropped before it starts if its client has left (or the server is stopping), and a
        ``cancellable`` one (it takes ``cancel=``) is stopped as it runs."""
        if pending["n"] >= limits.max_queue:
            raise BadRequest(f"server busy: {pending['n']} requests queued", 503)
        from cueball.physics import SimulationError

        cancel = service.Cancel()

        def run():
            cancel.check()
            return fn(*args, cancel=cancel) if cancellable else fn(*args)

        pending["n"] += 1
        live.add(cancel)
        watcher = asyncio.create_task(watch(request, cancel)) if request is not None else None
        t0 = time.perf_counter()
        try:
            result = await asyncio.get_running_loop().run_in_executor(pool, run)
        except SimulationError as exc:
            raise BadRequest(f"the simulation failed: {exc}", 422) from None
        except service.Cancelled:
            log.info("%s: cancelled after %.3f s", what, time.perf_counter() - t0)
            raise
        except RuntimeError as exc:  # the pool is shut down: the server is stopping
            raise service.Cancelled() from exc
        finally:
            pending["n"] -= 1
            live.discard(cancel)
            if watcher is not None:
                watcher.cancel()
        log.info("%s: %.3f s", what, time.perf_counter() - t0)
        return result

    app.state.stop = stop

    @app.get("/", response_class=HTMLResponse)
    async def index():
        return HTMLResponse((WEB / "index.html").read_text())

    app.mount("/static", StaticFiles(directory=WEB), name="static")

    @app.get("/api/info")
    async def info():
        return service.info(preds, limits, cfg.results is not None)

    @app.post("/api/world")
    def world(req: WorldIn):  # light: runs on the framework's thread pool, not the heavy one
        rec = service.sample(req.family, req.balls, req.seed, limits)
        return {**rec, "suggested": preds.suggest(req.family, req.balls)}

    @app.post("/api/simulate")
    async def simulate(req: SimulateIn):
        w = service.parse_world(req.world, limits)
        frames = service.check_frames(req.frames, limits)
        return await heavy(f"simulate {w.n_balls} balls {frames} frames",
                           service.simulate_world, w, frames)

    @app.post("/api/imagine")
    async def imagine(req: ImagineIn):
        w = service.parse_world(req.world, limits)
        frames = service.check_frames(req.frames, limits)
        ball = service.check_ball(w, req.ball)
        force = service.check_force(req.force)
        for m in req.models:
            preds[m]  # noqa: B018 (unknown names fail here, before queueing)
        return await heavy(f"imagine {w.n_balls} balls {frames} frames {','.join(req.models)}",
                           service.imagine_push, preds, w, ball, force, frames,
                           list(req.models), limits)

    @app.post("/api/glimpses")
    async def glimpses_(req: GlimpsesIn):
        w = service.parse_world(req.world, limits)
        preds.learned(req.model)
        service.check_glimpse_frames(req.positions, limits)
        return await heavy("glimpses", service.glimpses, preds, w, req.model, req.positions)

    @app.post("/api/plan")
    async def plan(req: PlanIn, request: Request):
        w = service.parse_world(req.world, limits)
        ball = service.check_ball(w, req.ball)
        preds[req.model]  # noqa: B018
        service.check_plan(w, ball, req.seed, limits)
        return await heavy(f"plan {req.task} {req.model}", service.plan_push, preds, w,
                           req.task, ball, req.target, req.target_ball, req.model, req.seed,
                           request=request, cancellable=True)

    @app.post("/api/timing")
    async def timing(req: TimingIn):
        rec = service.check_timing(req.model_dump())
        timings.append(rec)
        if rec:
            log.info("page: %s", ", ".join(f"{k} {v:.0f} ms" for k, v in rec.items()))
        return {"ok": True}

    @app.get("/api/timings")
    async def timings_():
        return {"timings": list(timings)}

    @app.get("/results", response_class=HTMLResponse)
    @app.get("/results/", response_class=HTMLResponse)
    async def results_index():
        return HTMLResponse(service.results_index(service.results_root(cfg.results)),
                            headers=SAFE_HEADERS)

    @app.get("/results/{path:path}")
    async def results_file(path: str):
        target = service.results_file(service.results_root(cfg.results), path)
        if target.suffix == ".md":
            return HTMLResponse(service.markdown_page(target, path), headers=SAFE_HEADERS)
        return FileResponse(target, headers=SAFE_HEADERS)

    return app


def serve(cfg: ServeConfig, echo: Callable[[str], None] = print) -> None:
    """Load the models, print the URL and serve until interrupted (uvicorn's log level follows
    ``cueball --quiet / --verbose``: :func:`cueball.logs.uvicorn_level`)."""
    import uvicorn

    from cueball.logs import LOGGER, uvicorn_level

    preds = Predictors(cfg.models, cfg.device)
    app = create_app(cfg, preds)
    echo(f"cueball serve: http://{_url_host(cfg.host)}:{cfg.port}/  (models: "
         f"{', '.join(preds.by_name)}" + (f"; results: {cfg.results}" if cfg.results else "")
         + ")")
    if not service.is_loopback(cfg.host):
        LOGGER.warning(f"warning: listening on {cfg.host}, reachable from other machines")
    logging.basicConfig(level=logging.getLogger("cueball").getEffectiveLevel(),
                        format="%(asctime)s %(name)s: %(message)s")

    class Server(uvicorn.Server):
        def handle_exit(self, sig, frame) -> None:  # SIGINT / SIGTERM: drop the work first
            app.state.stop()
            super().handle_exit(sig, frame)

    Server(uvicorn.Config(app, host=cfg.host, port=cfg.port, log_level=uvicorn_level(),
                          timeout_graceful_shutdown=3)).run()
