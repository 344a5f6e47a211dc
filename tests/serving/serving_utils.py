"""Helpers for the serving tests: bounded openpi clients, free ports, observations."""

from __future__ import annotations

import concurrent.futures
import functools
import socket
import time

import numpy as np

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
