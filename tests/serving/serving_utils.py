"""Helpers for the serving tests: bounded openpi clients, free ports, observations, the
scripts as processes."""

from __future__ import annotations

import concurrent.futures
import functools
import os
import pathlib
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[2]

# Seconds any single client call may take: generous, since the first probe compiles and a
# shared 2-core machine can be slow; the point is that nothing waits forever.
TIMEOUT = 600.0


def bounded(fn, *args, timeout: float = TIMEOUT, **kwargs):
    """Runs ``fn`` on a helper thread; fails the test if it takes longer than ``timeout``."""
    pool = concurrent.futures.ThreadPoolExecutor(1)
    try:
        return pool.submit(fn, *args, **kwargs).result(timeout=timeout)
    finally:
        pool.shutdown(wait=False)


def client(port: int, api_key: str | None = None, timeout: float = TIMEOUT):
    """The real ``openpi_client.WebsocketClientPolicy`` with a timeout on every receive."""
    from openpi_client import websocket_client_policy

    c = bounded(
        websocket_client_policy.WebsocketClientPolicy, "127.0.0.1", port, api_key, timeout=timeout
    )
    c._ws.recv = functools.partial(c._ws.recv, timeout=timeout)  # the client has no timeout
    return c


def raw_call(c, frame: bytes | str):
    """Sends a frame the client's packer would not make; returns the reply (str or bytes)."""
    c._ws.send(frame)
    return c._ws.recv()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout: float = 30.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"{what} not reached within {timeout} s")


def observation(size: int = 64, **extra) -> dict:
    """A valid observation with an empty region list (nothing to edit)."""
    image = np.zeros((size, size, 3), np.uint8)
    image[size // 2 :] = 200
    return {
        "observation/image": image,
        "prompt": "put the cup on the plate",
        "regions": [],
        **extra,
    }


def script_env() -> dict[str, str]:
    """The environment of a script run from the repository (CPU, unbuffered output)."""
    return {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu", "PYTHONUNBUFFERED": "1"}


def healthy(port: int) -> bool:
    """Whether a server answers ``GET /healthz`` with 200 on 127.0.0.1:``port``."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


def start_server(log_path: pathlib.Path, *flags: str, port: int, timeout: float = 600):
    """``experiments/serve_policy.py`` with ``flags`` on 127.0.0.1:``port``, its output to
    ``log_path``; returns (the process, the open log) once it is healthy, and kills it if it
    exits or is not healthy within ``timeout`` s."""
    log = log_path.open("w")
    cmd = [sys.executable, "experiments/serve_policy.py", *flags, "--host=127.0.0.1"]
    server = subprocess.Popen(
        [*cmd, f"--port={port}"], cwd=REPO, env=script_env(), stdout=log, stderr=subprocess.STDOUT
    )
    try:
        wait_for(lambda: server.poll() is not None or healthy(port), timeout, "the server up")
        assert server.poll() is None, log_path.read_text()[-3000:]
    except BaseException:
        stop(server)
        log.close()
        raise
    return server, log


def stop(process: subprocess.Popen, timeout: float = 60) -> None:
    """Kills ``process`` (SIGKILL) if it still runs and waits for it."""
    if process.poll() is None:
        process.kill()
    process.wait(timeout)
