"""The aiohttp side of ``[outputs.web]``: its routes, and ``serve``, which runs them.

Every response carries a strict Content-Security-Policy (nothing from outside, no inline code);
the live views' frames come from ``web_views``, the limits and credentials from ``web_guard``. A
viewer that takes no frame for ``send_timeout_s`` is dropped.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import ssl
import threading
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from typing import TYPE_CHECKING, Any

from aiohttp import web

from appliance.errors import OutputError
from appliance.outputs.web_guard import Connections, Credentials, Tracked
from appliance.outputs.web_status import finite
from appliance.outputs.web_views import LiveView

if TYPE_CHECKING:
    from appliance.outputs.web import WebOutput

log = logging.getLogger("fieldsense.output.web")
STATIC = {"app.js": "text/javascript", "style.css": "text/css", "index.html": "text/html"}
EVENT_PERIOD_S = 0.4  # server-sent events: at least twice a second
JANITOR_S = 0.5
BOUNDARY = "fieldsenseframe"
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; "
       "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


# ---- the application --------------------------------------------------------------------------
class Site:
    """Routes and their state for one ``WebOutput``."""

    def __init__(self, output: WebOutput, credentials: Credentials, connections: Connections) -> None:
        self.output, self.credentials, self.connections = output, credentials, connections
        self.pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="web-encode")
        self.views: dict[tuple[str, int | None, int], LiveView] = {}
        self.event_clients = 0
        self.dropped_viewers = 0

    def app(self) -> web.Application:
        app = web.Application(client_max_size=self.output.config.max_request_bytes,
                              middlewares=[self._guard])
        app.router.add_get("/", self.page)
        app.router.add_get("/static/{name}", self.static)
        app.router.add_get("/api/info", self.api_info)
        app.router.add_get("/api/status", self.api_status)
        app.router.add_get("/api/history", self.api_history)
        app.router.add_get("/api/registers", self.api_document)
        app.router.add_get("/api/config", self.api_document)
        app.router.add_get("/api/jsonl", self.api_jsonl)
        app.router.add_get("/events", self.events)
        app.router.add_get("/stream/{device}", self.stream)
        app.router.add_get("/snapshot/{device}", self.snapshot)
        return app

    @web.middleware
    async def _guard(self, request: web.Request,
                     handler: Callable[[web.Request], Awaitable[web.StreamResponse]]) -> web.StreamResponse:
        key = id(request.protocol)
        self.connections.begin(key)
        try:
            if self.credentials.required and not self.credentials.allows(request):
                response: web.StreamResponse = web.Response(
                    status=401, text="credentials required\n",
                    headers={"WWW-Authenticate": 'Basic realm="fieldsense"'})
            else:
                response = await handler(request)
        except web.HTTPException as exc:  # answered as a plain response, with our headers
            response = web.Response(status=exc.status, text=exc.text, headers=exc.headers)
        finally:
            self.connections.end(key)
        _secure_headers(response)
        return response

    async def page(self, request: web.Request) -> web.StreamResponse:
        return self._file("index.html")

    async def static(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        if name not in STATIC:
            raise web.HTTPNotFound()
        return self._file(name)

    @staticmethod
    def _file(name: str) -> web.Response:
        body = resources.files("appliance.outputs").joinpath("web_static", name).read_bytes()
        return web.Response(body=body, content_type=STATIC[name], charset="utf-8")

    async def api_info(self, request: web.Request) -> web.StreamResponse:
        output = self.output
        info = output.info
        kinds = getattr(info.config, "devices", {}) if info.config is not None else {}
        devices = [{"name": name, "kind": str(getattr(kinds.get(name), "kind", "camera")),
                    "readers": [n for n, _ in output.readers.get(name, [])]} for name in info.devices]
        return _json({"site": getattr(getattr(info.config, "site", None), "name", "site"),
                      "devices": devices,
                      "estimators": [{"name": n, "type": t} for n, (t, _) in info.estimators.items()],
                      "plots": output.plots, "history_s": output.config.history_s})

    async def api_status(self, request: web.Request) -> web.StreamResponse:
        report = await asyncio.get_running_loop().run_in_executor(self.pool, self.output.view.report)
        if report is None:
            return _json({"error": "no tick yet"}, status=503)
        return _json(report)

    async def api_history(self, request: web.Request) -> web.StreamResponse:
        points = list(self.output.history)
        return _json({"t": [t for t, _ in points],
                      "series": {k: [p.get(k) for _, p in points] for k in self.output.plots}})

    async def api_document(self, request: web.Request) -> web.StreamResponse:
        name = "registers" if request.path.endswith("registers") else "config"
        documents = self.output.info.documents
        if name not in documents:
            raise web.HTTPNotFound(text=f"no {name} document\n")
        text = await asyncio.get_running_loop().run_in_executor(self.pool, documents[name])
        kind = "application/json" if name == "registers" else "text/plain"
        return web.Response(text=text, content_type=kind, charset="utf-8")

    async def api_jsonl(self, request: web.Request) -> web.StreamResponse:
        from appliance.outputs.jsonl import result_record

        records = list(self.output.records)
        lines = [json.dumps(finite(result_record(n, tick, r)), allow_nan=False) for n, tick, r in records]
        return web.Response(text="".join(line + "\n" for line in lines),
                            content_type="application/x-ndjson", charset="utf-8",
                            headers={"Content-Disposition": 'attachment; filename="fieldsense-last.jsonl"'})

    async def events(self, request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                               "Cache-Control": "no-store"})
        _secure_headers(response)
        await response.prepare(request)
        self.event_clients += 1
        loop = asyncio.get_running_loop()
        try:
            while True:
                report = await loop.run_in_executor(self.pool, self.output.view.report)
                latest = self.output.latest
                if report is not None and latest is not None:
                    message = {"t": latest.wall, "status": report,
                               "plot": self.output.plot_point(latest)}
                    data = json.dumps(finite(message), allow_nan=False)
                    await asyncio.wait_for(response.write(f"data: {data}\n\n".encode()),
                                           self.output.config.send_timeout_s)
                await asyncio.sleep(EVENT_PERIOD_S)
        except (ConnectionError, TimeoutError, asyncio.CancelledError):
            pass
        finally:
            self.event_clients -= 1
        return response

    def _view(self, request: web.Request) -> LiveView:
        device = request.match_info["device"]
        if device not in self.output.info.devices:
            raise web.HTTPNotFound(text=f"no device {device!r}\n")
        try:
            width = int(request.query["width"]) if "width" in request.query else None
            quality = int(request.query.get("quality", self.output.config.jpeg_quality))
        except ValueError:
            raise web.HTTPBadRequest(text="width and quality are integers\n") from None
        if (width is not None and not 16 <= width <= 4096) or not 10 <= quality <= 100:
            raise web.HTTPBadRequest(text="width 16..4096 px, quality 10..100\n")
        key = (device, width, quality)
        if key not in self.views:
            self.views[key] = LiveView(self.output, device, width, quality, self.pool)
        return self.views[key]

    async def stream(self, request: web.Request) -> web.StreamResponse:
        view = self._view(request)
        response = web.StreamResponse(headers={
            "Content-Type": f"multipart/x-mixed-replace; boundary={BOUNDARY}",
            "Cache-Control": "no-store"})
        _secure_headers(response)
        await response.prepare(request)
        queue = view.join()
        try:
            while True:
                data = await queue.get()
                part = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
                        .encode() + data + b"\r\n")
                await asyncio.wait_for(response.write(part), self.output.config.send_timeout_s)
        except TimeoutError:
            self.dropped_viewers += 1
            log.warning("web: a viewer of %s took no frame for %.0f s; dropped", view.device,
                        self.output.config.send_timeout_s)
            with contextlib.suppress(Exception):
                request.transport.abort()  # type: ignore[union-attr]  # open while we answer
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            view.leave(queue)
        return response

    async def snapshot(self, request: web.Request) -> web.StreamResponse:
        view = self._view(request)
        queue = view.join()
        try:
            data = await asyncio.wait_for(queue.get(), 5.0)
        except TimeoutError:
            raise web.HTTPServiceUnavailable(text="no frame within 5 s\n") from None
        finally:
            view.leave(queue)
        return web.Response(body=data, content_type="image/jpeg")

    def counters(self) -> dict[str, int]:
        return {"web_connections": len(self.connections.open), "web_connections_peak": self.connections.peak,
                "web_refused": self.connections.refused + self.connections.evicted,
                "web_timed_out": self.connections.timed_out,
                "web_viewers_dropped": self.dropped_viewers}


def _json(value: Any, status: int = 200) -> web.Response:
    return web.Response(text=json.dumps(finite(value), allow_nan=False), status=status,
                        content_type="application/json", headers={"Cache-Control": "no-store"})


def _secure_headers(response: web.StreamResponse) -> None:
    if response.prepared:
        return
    response.headers.setdefault("Content-Security-Policy", CSP)
    response.headers.setdefault("X-Content-Type-Options", "nosniff")
    response.headers.setdefault("Referrer-Policy", "no-referrer")
    response.headers.setdefault("Cross-Origin-Resource-Policy", "same-origin")


def _tls(config: Any) -> ssl.SSLContext | None:
    if not config.tls:
        return None
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        context.load_cert_chain(config.cert, config.key)
    except (OSError, ssl.SSLError) as exc:
        raise OutputError(f"outputs.web.cert: cannot load {config.cert} / {config.key}: {exc}") from exc
    return context


async def serve(output: WebOutput, stop: asyncio.Event, ready: threading.Event) -> None:
    """Listen, set ``output.port``/``url``, signal ``ready``, serve until ``stop``."""
    config = output.config
    credentials = Credentials.load(config.token_file, config.password_file)
    context = _tls(config)
    connections = Connections(config.max_connections, config.header_timeout_s, config.idle_timeout_s)
    site = Site(output, credentials, connections)
    output.site = site
    runner = web.AppRunner(site.app(), access_log=None, keepalive_timeout=config.idle_timeout_s,
                           max_line_size=4096, max_field_size=4096, max_headers=64)
    await runner.setup()
    server = runner.server
    assert server is not None
    loop = asyncio.get_running_loop()
    listener = await loop.create_server(lambda: Tracked(server(), connections), config.bind,
                                        config.port, ssl=context, backlog=512)
    port = listener.sockets[0].getsockname()[1]
    host = f"[{config.bind}]" if ":" in config.bind else config.bind
    output.url = f"{'https' if context else 'http'}://{host}:{port}/"
    output.port = port
    ready.set()

    async def janitor() -> None:
        while True:
            await asyncio.sleep(JANITOR_S)
            connections.sweep()

    sweeper = asyncio.create_task(janitor())
    try:
        await stop.wait()
    finally:
        sweeper.cancel()
        listener.close()
        for connection in list(connections.open.values()):
            connection.transport.abort()
        await runner.cleanup()
        site.pool.shutdown(wait=False, cancel_futures=True)
