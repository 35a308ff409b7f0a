"""The dashboard server: our static page, a WebSocket stream, pass control, access control.

Routes (every one behind :class:`AccessGuard`):

* ``GET /``                 the dashboard page (live/static/index.html)
* ``GET /static/NAME``      its CSS and JS
* ``WS  /ws``               config once, then the estimate at ``publish_hz``; the page sends
                            ``{"type": "latency", "samples": [ms, ...]}`` back
* ``POST /api/pass/start``  ``{"welder": "..."}`` -> start recording a pass
* ``POST /api/pass/stop``   stop it (processed in the background; report link follows)
* ``GET /api/stats``        counters, health, latency reported by pages (for the benchmark)
* ``GET /passes/ID/report.html`` (and its files) the processed pass's report

Access.  A random token (``secrets.token_urlsafe``) is made at start.  The socket, the
control actions and the stats always need it (so another web page in the same browser
cannot drive or read the dashboard); the local page carries it.  With ``network=True``
(``--host`` other than loopback) every request needs it: ``?token=`` once (a cookie
then carries it), or ``Authorization: Bearer TOKEN``.  Missing -> 401, wrong -> 403.
Bodies above ``MAX_BODY`` bytes get 413; socket messages above ``MAX_WS_MESSAGE`` close
that socket only; malformed socket messages get an error reply.  None of it touches
the engine, so the pass goes on.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import math
import secrets
import time
from http.cookies import SimpleCookie
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from starlette.websockets import WebSocketState

log = logging.getLogger(__name__)

MAX_BODY = 16 * 1024  # bytes of an HTTP request body
MAX_WS_MESSAGE = 64 * 1024  # bytes of one socket message (uvicorn ws_max_size)
COOKIE = "weldsense_token"
LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}


def static_dir() -> Path:
    return Path(str(resources.files("weldsense.live") / "static"))


class AccessGuard:
    """ASGI middleware: token checks, Host check, body size limit (see module docstring)."""

    def __init__(self, app, token: str, network: bool, allowed_hosts: set[str] | None = None):
        self.app = app
        self.token = token
        self.network = network
        self.allowed_hosts = allowed_hosts

    def _given(self, scope) -> str | None:
        qs = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if "token" in qs:
            return qs["token"][0]
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip()
        if "x-weldsense-token" in headers:
            return headers["x-weldsense-token"]
        if "cookie" in headers:
            c = SimpleCookie()
            try:
                c.load(headers["cookie"])
            except Exception:
                return None
            if COOKIE in c:
                return c[COOKIE].value
        return None

    def _needs_token(self, scope) -> bool:
        if self.network or scope["type"] == "websocket":
            return True
        path = scope.get("path", "")
        return path.startswith("/api/")

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        if self.allowed_hosts is not None:
            host = headers.get("host", "")
            if host not in self.allowed_hosts:  # DNS rebinding: only our own names reach us
                return await self._deny(scope, receive, send, 403, "unknown Host header")
        if self._needs_token(scope):
            given = self._given(scope)
            if given is None:
                return await self._deny(scope, receive, send, 401, "access token required")
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return await self._deny(scope, receive, send, 403, "wrong access token")
        if scope["type"] == "http":
            cl = headers.get("content-length")
            if cl is not None:
                try:
                    too_big = int(cl) > MAX_BODY
                except ValueError:
                    too_big = True
                if too_big:
                    return await self._deny(scope, receive, send, 413, "request too large")
            receive = self._limited(receive)
        return await self.app(scope, receive, send)

    @staticmethod
    def _limited(receive):
        seen = 0

        async def wrapped():
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > MAX_BODY:
                    raise _TooLarge()
            return msg

        return wrapped

    @staticmethod
    async def _deny(scope, receive, send, status: int, text: str):
        if scope["type"] == "websocket":
            await receive()  # websocket.connect
            await send({"type": "websocket.close", "code": 1008, "reason": text})
            return
        body = json.dumps({"error": text}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


class _TooLarge(Exception):
    pass


class _BadRequest(Exception):
    pass


def _finite(obj):
    """NaN / inf -> None, recursively (JSON has no NaN; the page shows a dash)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def _dumps(obj) -> str:
    return json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False, default=str)


def create_app(engine, *, token: str | None = None, network: bool = False, allowed_hosts=None):
    """The ASGI app for ``engine`` behind :class:`AccessGuard`; returns (app, token).

    ``allowed_hosts``: the Host header values accepted (e.g. {"127.0.0.1:8765"}), None for any.
    """
    token = token or secrets.token_urlsafe(24)
    static = static_dir()
    clients: set = set()

    async def broadcaster():
        """One snapshot per tick, handed to every client's queue (the slow one drops, not the rest)."""
        period = 1.0 / engine.settings.publish_hz
        next_t = time.monotonic()
        last_seq = None
        last_health = 0.0
        while True:
            next_t += period
            now = time.monotonic()
            if next_t < now:
                next_t = now + period
            await asyncio.sleep(next_t - now)
            if not clients:
                continue
            try:
                snap = engine.snapshot()
                if snap["seq"] == last_seq and now - last_health < 0.25:
                    continue  # nothing new; health still goes out 4 times a second
                last_seq, last_health = snap["seq"], now
                snap["sent_ms"] = time.time() * 1e3
                text = _dumps(snap)
            except Exception:  # never let one bad snapshot stop the stream
                log.exception("dashboard: snapshot failed")
                continue
            for q in list(clients):
                if q.full():
                    try:
                        q.get_nowait()
                    except asyncio.QueueEmpty:
                        pass
                q.put_nowait(text)

    from contextlib import asynccontextmanager

    @asynccontextmanager
    async def lifespan(app):
        task = asyncio.create_task(broadcaster())
        try:
            yield
        finally:
            task.cancel()

    app = FastAPI(title="weldsense live", docs_url=None, redoc_url=None, openapi_url=None, lifespan=lifespan)

    @app.exception_handler(_TooLarge)
    async def _too_large(request, exc):
        return JSONResponse({"error": "request too large"}, status_code=413)

    def _page() -> str:
        html = (static / "index.html").read_text(encoding="utf-8")
        return html.replace("__WELDSENSE_TOKEN__", token)

    @app.get("/", response_class=HTMLResponse)
    async def index(request: Request):
        resp = HTMLResponse(_page(), headers={"Cache-Control": "no-store",
                                              "Content-Security-Policy": "default-src 'self'; connect-src 'self' ws: wss:; img-src 'self' data:; style-src 'self'; script-src 'self'"})
        if network:
            resp.set_cookie(COOKIE, token, httponly=True, samesite="strict")
        return resp

    @app.get("/favicon.ico")
    async def favicon():
        return Response(status_code=204)

    @app.get("/static/{name}")
    async def static_file(name: str):
        p = (static / name).resolve()
        if p.parent != static.resolve() or not p.is_file() or name == "index.html":
            return JSONResponse({"error": "not found"}, status_code=404)
        return FileResponse(p, headers={"Cache-Control": "no-store"})

    @app.get("/api/config")
    async def config():
        return engine.config()

    @app.get("/api/stats")
    async def stats():
        return JSONResponse(json.loads(_dumps(engine.stats())))

    async def _json_body(request: Request) -> dict:
        body = await request.body()
        if not body:
            return {}
        try:
            data = json.loads(body)
        except ValueError:
            raise _BadRequest("body is not JSON") from None
        if not isinstance(data, dict):
            raise _BadRequest("body must be a JSON object")
        return data

    @app.exception_handler(_BadRequest)
    async def _bad(request, exc):
        return JSONResponse({"error": str(exc)}, status_code=400)

    @app.post("/api/pass/start")
    async def pass_start(request: Request):
        data = await _json_body(request)
        welder = data.get("welder")
        if welder is not None and (not isinstance(welder, str) or len(welder) > 80):
            return JSONResponse({"error": "welder must be a name of at most 80 characters"}, status_code=400)
        try:
            info = await asyncio.to_thread(engine.start_pass, (welder or "").strip() or None)
        except Exception as exc:
            return JSONResponse({"error": str(exc)}, status_code=409)
        return info.to_dict()

    @app.post("/api/pass/stop")
    async def pass_stop(request: Request):
        await _json_body(request)
        info = await asyncio.to_thread(engine.stop_pass)
        if info is None:
            return JSONResponse({"error": "no pass is recording"}, status_code=409)
        return info.to_dict()

    @app.get("/passes/{pid}/{name:path}")
    async def pass_file(pid: str, name: str):
        info = next((p for p in engine.passes if p.id == pid), None)
        if info is None or info.report is None:
            return JSONResponse({"error": "no report for this pass (yet)"}, status_code=404)
        root = info.report.parent.resolve()
        p = (root / name).resolve()
        if root not in p.parents or not p.is_file():
            return JSONResponse({"error": "not found"}, status_code=404)
        return FileResponse(p)

    @app.websocket("/ws")
    async def ws(websocket: WebSocket):
        await websocket.accept()
        q: asyncio.Queue = asyncio.Queue(maxsize=2)
        clients.add(q)
        await websocket.send_text(_dumps(engine.config()))

        async def sender():
            while True:
                text = await q.get()
                await websocket.send_text(text)

        task = asyncio.create_task(sender())
        try:
            while True:
                text = await websocket.receive_text()
                reply = _on_message(engine, text)
                if reply is not None:
                    await websocket.send_text(_dumps(reply))
        except (WebSocketDisconnect, RuntimeError, KeyError):
            pass
        finally:
            clients.discard(q)
            task.cancel()
            if websocket.application_state != WebSocketState.DISCONNECTED:
                try:
                    await websocket.close()
                except Exception:
                    pass

    return AccessGuard(app, token, network, allowed_hosts), token


def _on_message(engine, text: str):
    """Handle one socket message from a page; malformed ones get an error reply."""
    if len(text) > MAX_WS_MESSAGE:
        return {"type": "error", "error": "message too large"}
    try:
        msg = json.loads(text)
    except ValueError:
        return {"type": "error", "error": "message is not JSON"}
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        return {"type": "error", "error": "expected an object with a 'type'"}
    kind = msg["type"]
    if kind == "latency":
        samples = msg.get("samples")
        if not isinstance(samples, list) or len(samples) > 1000:
            return {"type": "error", "error": "latency: expected 'samples', a list of at most 1000 numbers"}
        engine.report_latency(samples)
        return None
    if kind == "ping":
        return {"type": "pong", "t": msg.get("t") if isinstance(msg.get("t"), (int, float)) else None}
    return {"type": "error", "error": f"unknown message type {kind[:40]!r}"}
