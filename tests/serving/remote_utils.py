"""Helpers for the remote-policy tests: upstream servers (this project's, a hung one) and the
policy a seed-honouring upstream computes, in process."""

from __future__ import annotations

import contextlib
import threading

import numpy as np
import websockets.sync.server

from byovla_jax.policies.base import Policy
from byovla_jax.policies.remote import request_seeds
from byovla_jax.serving import wire
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ServedPolicy, step_key


class SeededRows(Policy):
    """What a seed-honouring upstream serving ``inner`` answers a ``RemotePolicy``: row b,
    sample k is ``inner`` on frame b with the key of an episode of seed
    ``request_seeds(key, K)[k]`` at its step 0. A host policy, like the remote one."""

    def __init__(self, inner: Policy):
        self.inner, self.image_size = inner, inner.image_size

    def sample_actions(self, key, images, instruction, num_samples):
        """f32[B, K, T, A], sample k from its own seeded call of ``inner`` on all rows."""
        seeds = request_seeds(key, num_samples)
        chunks = [
            np.asarray(self.inner.sample_actions(step_key(int(s), 0), images, instruction, 1))
            for s in seeds
        ]
        return np.concatenate(chunks, axis=1)


@contextlib.contextmanager
def upstream(served: ServedPolicy, port: int = 0):
    """This project's server for ``served`` on 127.0.0.1 (port 0: any free one)."""
    server = PolicyServer(served, "127.0.0.1", port).start()
    try:
        yield server
    finally:
        server.stop()


@contextlib.contextmanager
def hung_upstream(metadata: dict, port: int = 0):
    """A websocket server on ``port`` (0: any free one) that sends ``metadata`` and then never
    answers (a stuck model)."""

    def handler(ws):
        ws.send(wire.pack(metadata))
        for _ in ws:  # read and never reply
            pass

    server = websockets.sync.server.serve(handler, "127.0.0.1", port)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.socket.getsockname()[1]
    finally:
        server.shutdown()
        thread.join(10)
