"""A websocket server that speaks ``openpi-client``'s protocol for a ``ServedPolicy``.

    server = PolicyServer(served, host="127.0.0.1", port=8000, api_key=None)
    server.serve_forever()                 # blocking (Ctrl-C / SIGTERM stop it)
    # or, beside other work (tests, benchmarks):
    with PolicyServer(served, port=0).start() as server:   # port 0: any free port
        ... server.port ...

Per connection: the API key is checked in the HTTP handshake (``Authorization: Api-Key
<key>``, as the client sends it; a wrong or missing key gets HTTP 401 before a session
exists), then the metadata frame is sent, then each binary frame is answered in turn:

    control message  -> {"__ack__": ...}                      (binary)
    observation      -> {"actions": f32[T, A], "byovla", "episode", "server_timing"}
    anything bad     -> a text frame "byovla-jax server: ..." (the client raises
                        RuntimeError); the connection and its episode stay usable
    policy down      -> a text frame "byovla-jax server: the policy is unavailable, ..."
                        (``wire.UNAVAILABLE``; ``PolicyUnavailable``: a remote policy's
                        server is gone or too slow); the episode has not advanced, so the
                        robot sends the same observation again (``serving.retry``)

Concurrency: connections are asyncio tasks; every session call (all model work) runs on ONE
worker thread (``batching.ModelWorker``), first come first served, so sessions never run the
model at once and a client that is slow to send or to read only waits for itself.
Observations of several robots are batched: the worker gathers the ones waiting, and those
that arrive within ``max_wait_ms`` (default 5), up to ``max_batch`` (default 8), into one
``batching.step_batch``; it waits no longer once every open session has a request in, so
one robot alone is never delayed (``max_batch=1``: no batching). A connection that closes,
cleanly or not, drops its session. ``GET /healthz`` answers 200 "OK".

Frames: a frame over ``max_frame_bytes`` is refused with an error text frame and the
connection stays open; one over ``hard_max_frame_bytes`` (the websocket's own limit, 4x by
default) closes that connection with code 1009, since it is not even read.
"""

from __future__ import annotations

import asyncio
import hmac
import http
import itertools
import logging
import signal
import threading
import time
import traceback

import websockets
from websockets.asyncio.server import ServerConnection, serve

from byovla_jax.policies.base import PolicyUnavailable
from byovla_jax.serving import wire
from byovla_jax.serving.batching import DEFAULT_MAX_BATCH, DEFAULT_MAX_WAIT_MS, ModelWorker
from byovla_jax.serving.session import ServedPolicy, Session
from byovla_jax.serving.wire import ProtocolError

log = logging.getLogger(__name__)
ERROR_PREFIX = "byovla-jax server: "
DEFAULT_MAX_FRAME_BYTES = 16 * 2**20


class PolicyServer:
    """Serves one ``ServedPolicy``; see the module docstring."""

    def __init__(
        self,
        served: ServedPolicy,
        host: str = "127.0.0.1",
        port: int = 8000,
        *,
        api_key: str | None = None,
        max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES,
        hard_max_frame_bytes: int | None = None,
        max_batch: int = DEFAULT_MAX_BATCH,
        max_wait_ms: float = DEFAULT_MAX_WAIT_MS,
    ):
        self.served, self.host, self.port = served, host, int(port)
        self.api_key = api_key or None
        self.max_frame_bytes = int(max_frame_bytes)
        self.hard_max_frame_bytes = int(hard_max_frame_bytes or 4 * self.max_frame_bytes)
        if self.hard_max_frame_bytes < self.max_frame_bytes:
            raise ValueError("hard_max_frame_bytes must be >= max_frame_bytes")
        self._ids = itertools.count()
        self.sessions: dict[int, Session] = {}  # open connections (event loop thread only)
        self._worker = ModelWorker(max_batch, max_wait_ms, lambda: len(self.sessions))
        self.counts = {"connections": 0, "refused": 0, "requests": 0, "errors": 0, "steps": 0}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._startup_error: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle

    def metadata(self) -> dict:
        """The served policy's metadata and the server's limits (frame and prompt bytes),
        batching settings and whether an API key is required."""
        return {
            **self.served.metadata(),
            "max_frame_bytes": self.max_frame_bytes,
            "max_prompt_bytes": wire.MAX_PROMPT_BYTES,
            "batching": {
                "max_batch": self._worker.max_batch,
                "max_wait_ms": self._worker.max_wait_ms,
            },
            "api_key_required": self.api_key is not None,
        }

    def stats(self) -> dict:
        """Counters, and ``batches``: how many batches of each size ran."""
        return {"open_sessions": len(self.sessions), **self.counts, "batches": self._worker.batches}

    def serve_forever(self) -> None:
        """Serves in this thread until SIGINT / SIGTERM."""
        asyncio.run(self._main(install_signals=True))

    def start(self, timeout: float = 30.0) -> PolicyServer:
        """Serves on a background thread; returns once listening (``self.port`` is set)."""
        if self._thread is not None:
            raise RuntimeError("server already started")
        self._thread = threading.Thread(
            target=lambda: asyncio.run(self._main()), name="byovla-server", daemon=True
        )
        self._thread.start()
        if not self._ready.wait(timeout):
            raise RuntimeError(f"the server did not start listening within {timeout} s")
        if self._startup_error is not None:
            raise RuntimeError(f"the server failed to start: {self._startup_error}")
        return self

    def stop(self, timeout: float = 30.0) -> None:
        """Closes every connection, stops listening and joins the threads."""
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError(f"the server thread did not stop within {timeout} s")
        self._worker.close(timeout)

    def __enter__(self) -> PolicyServer:
        """The server itself (``with PolicyServer(...).start() as server:``)."""
        return self

    def __exit__(self, *exc) -> None:
        """Stops the server (``stop``)."""
        self.stop()

    async def _main(self, install_signals: bool = False) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        if install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._loop.add_signal_handler(sig, self._stop.set)
        try:
            async with serve(
                self._handler,
                self.host,
                self.port,
                compression=None,
                max_size=self.hard_max_frame_bytes,
                process_request=self._process_request,
            ) as server:
                self.port = server.sockets[0].getsockname()[1]
                log.info("serving %r on ws://%s:%d", self.served.name, self.host, self.port)
                self._ready.set()
                await self._stop.wait()
        except BaseException as e:  # noqa: BLE001 - reported to start() / the caller
            if not self._ready.is_set():
                self._startup_error = e
                self._ready.set()
            if install_signals:
                raise
            log.exception("the server stopped on an error")

    # ------------------------------------------------------------------ connections

    def _process_request(self, connection: ServerConnection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if self.api_key is not None:
            header = request.headers.get("Authorization", "")
            scheme, _, given = header.partition(" ")
            ok = scheme.lower() == "api-key" and hmac.compare_digest(
                given.strip().encode(), self.api_key.encode()
            )
            if not ok:
                self.counts["refused"] += 1
                log.warning("refused %s: wrong or missing API key", connection.remote_address)
                return connection.respond(
                    http.HTTPStatus.UNAUTHORIZED,
                    "wrong or missing API key (header 'Authorization: Api-Key <key>')\n",
                )
        return None

    async def _run(self, fn, *args):
        return await asyncio.wrap_future(self._worker.call(fn, *args))

    async def _handler(self, ws: ServerConnection) -> None:
        sid = next(self._ids)
        self.counts["connections"] += 1
        try:
            session = await self._run(self.served.new_session)
        except Exception as e:  # noqa: BLE001 - tell the client, keep serving
            log.exception("could not create a session")
            await ws.send(f"{ERROR_PREFIX}could not create a session: {e}")
            return
        self.sessions[sid] = session
        log.info("connection %d from %s opened", sid, ws.remote_address)
        try:
            await ws.send(wire.pack(self.metadata()))
            prev_total_ms = None
            async for message in ws:
                t0 = time.perf_counter()
                self.counts["requests"] += 1
                reply = await self._answer(session, message, t0, prev_total_ms)
                await ws.send(reply)
                prev_total_ms = (time.perf_counter() - t0) * 1000
        except websockets.ConnectionClosed:
            pass
        finally:
            del self.sessions[sid]  # the session (episode state, wrapper) goes with it
            log.info("connection %d closed (%d steps)", sid, session.steps)

    async def _answer(self, session: Session, message, t0: float, prev_total_ms) -> bytes | str:
        """The reply frame: msgpack bytes, or an error text."""
        try:
            request = wire.decode_request(message, self.max_frame_bytes)
            if wire.CTRL in request:
                name = request[wire.CTRL]
                if not isinstance(name, str) or len(name.encode()) > wire.MAX_NAME_BYTES:
                    raise ProtocolError(
                        f"{wire.CTRL!r} must be a string of at most {wire.MAX_NAME_BYTES} bytes"
                    )
                return wire.pack(await self._run(session.control, request))
            obs = wire.parse_observation(request, self.served.image_key)
            t1 = time.perf_counter()
            reply = await asyncio.wrap_future(self._worker.step(session, obs))
            self.counts["steps"] += 1
            timing = reply["server_timing"]
            timing["decode_ms"] = (t1 - t0) * 1000
            timing["infer_ms"] = (time.perf_counter() - t1) * 1000  # openpi's name
            if prev_total_ms is not None:
                timing["prev_total_ms"] = prev_total_ms
            return wire.pack(reply)
        except ProtocolError as e:
            self.counts["errors"] += 1
            return f"{ERROR_PREFIX}bad request: {e}"
        except PolicyUnavailable as e:  # the upstream of a remote policy: retry later
            self.counts["errors"] += 1
            log.warning("the policy is unavailable: %s", e)
            return f"{ERROR_PREFIX}{wire.UNAVAILABLE}, the episode is kept: {e}"
        except Exception as e:  # noqa: BLE001 - a failing request must not end the server
            self.counts["errors"] += 1
            log.exception("request failed")
            return (
                f"{ERROR_PREFIX}internal error while answering ({type(e).__name__}: {e})\n"
                + traceback.format_exc()
            )
