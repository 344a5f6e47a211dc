"""A policy served elsewhere: any openpi-protocol websocket server, through ``openpi-client``.

    policy = RemotePolicy("ws://gpu-box:8000", keys="libero")     # or create_policy("remote", ...)
    policy.sample_actions(key, images uint8[B, H, W, 3], "put the cup ...", K) -> f32[B, K, T, A]

Data flow of one call: the B frames and K samples become B * K requests, each an
observation map in the server's keys (``ObservationKeys``: the frame under ``image``, the
instruction under ``prompt``, the other inputs a server expects, such as a wrist camera or the
robot's state, from ``observe_fields`` or zeros of their ``fill`` shapes); the requests go
over up to ``connections`` websocket connections at once (each one ``openpi_client``'s
``WebsocketClientPolicy``; a batching server, this project's included, runs concurrent
requests in one model call), and each reply's ``actions`` f32[T, A] lands in row b, sample k.

Randomness. A server that honours a per-request seed (``seeds``: this project's server,
whose metadata says ``episode.honours_seeds``) gets sample k's seed ``request_seeds(key,
K)[k]`` in every row, sent as ``{"episode_start": True, "seed": s}``: rows share their noise
(common random numbers, as the ``Policy`` contract asks) and the same key gives the same
actions. A stock openpi server draws fresh noise per request; the policy then declares
``shared_noise = False`` and the probe measures and subtracts the noise floor
(``probe_program.NOISE_FLOOR_REGIONS``).

Bounds. Connecting waits at most ``connect_timeout`` s, a reply at most ``request_timeout``
s; a connection that fails is reopened up to ``retries`` times with exponential backoff from
``backoff_s`` (a request is stateless, so it is sent again). A server that is gone or too
slow raises ``PolicyUnavailable`` naming it; an error text the server sends back raises
``RemoteError`` (not retried).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import queue
import threading
import time
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from byovla_jax.policies.base import Policy, PolicyUnavailable
from byovla_jax.validate import check_images, check_num_samples


@dataclasses.dataclass(frozen=True)
class ObservationKeys:
    """Where the frame and the instruction go in a server's observation map.

    Attributes:
      image: the key of the primary camera, uint8[H, W, 3] (the frame BYOVLA edits).
      prompt: the key of the instruction (str).
      fill: the server's other inputs as ``{key: (shape, dtype)}``, sent as zeros unless the
        robot's own values come through ``observe_fields``.
    """

    image: str = "observation/image"
    prompt: str = "prompt"
    fill: Mapping[str, tuple[tuple[int, ...], str]] = dataclasses.field(default_factory=dict)

    @classmethod
    def of(cls, keys: str | Mapping[str, Any] | ObservationKeys) -> ObservationKeys:
        """A preset by name (``KEY_PRESETS``), a ``{image, prompt, fill}`` mapping, or itself."""
        if isinstance(keys, ObservationKeys):
            return keys
        if isinstance(keys, str):
            if keys not in KEY_PRESETS:
                raise ValueError(f"unknown key preset {keys!r}; known: {sorted(KEY_PRESETS)}")
            return KEY_PRESETS[keys]
        fill = {
            k: (tuple(int(s) for s in v[0]), str(v[1])) for k, v in keys.get("fill", {}).items()
        }
        return cls(keys.get("image", cls.image), keys.get("prompt", cls.prompt), fill)

    def zeros(self) -> dict[str, np.ndarray]:
        """The ``fill`` inputs as zero arrays."""
        return {k: np.zeros(shape, dtype) for k, (shape, dtype) in self.fill.items()}


_WRIST = ((224, 224, 3), "uint8")
# What openpi's example clients send (Physical-Intelligence/openpi at 15a9616, 2026-06-16):
# examples/libero/main.py: "observation/image" and "observation/wrist_image" (uint8 224 x 224
# x 3, resize_with_pad), "observation/state" (8: eef position, axis-angle, gripper qpos),
# "prompt"; examples/droid/main.py: "observation/exterior_image_1_left" and
# "observation/wrist_image_left" (uint8 224 x 224 x 3), "observation/joint_position" (7),
# "observation/gripper_position" (1), "prompt". Their servers read the same keys
# (src/openpi/policies/libero_policy.py, droid_policy.py: make_*_example).
KEY_PRESETS: dict[str, ObservationKeys] = {
    "byovla": ObservationKeys(),
    "libero": ObservationKeys(
        "observation/image",
        "prompt",
        {"observation/wrist_image": _WRIST, "observation/state": ((8,), "float32")},
    ),
    "droid": ObservationKeys(
        "observation/exterior_image_1_left",
        "prompt",
        {
            "observation/wrist_image_left": _WRIST,
            "observation/joint_position": ((7,), "float32"),
            "observation/gripper_position": ((1,), "float32"),
        },
    ),
}
SEED_KEYS = ("episode_start", "seed")  # what a seeded request adds (this project's server)


class RemoteError(RuntimeError):
    """The server answered a request with an error text (a bad request, a failing model)."""


def request_seeds(key: jax.Array, num_samples: int) -> np.ndarray:
    """int64[K] seeds in [0, 2**31) of the K samples of a call with ``key``: the seed sample k
    sends in every row (common random numbers)."""
    bits = jax.random.bits(key, (num_samples,), np.uint32)
    return np.asarray(jax.device_get(bits)).astype(np.int64) >> 1


def honours_seeds(metadata: Mapping[str, Any]) -> bool:
    """Whether a server's metadata says it honours a request's seed (this project's server)."""
    episode = metadata.get("episode")
    if not isinstance(episode, Mapping):
        return False
    return bool(episode.get("honours_seeds", "seed_key" in episode))


class _Link:
    """One websocket connection: ``openpi_client``'s client with bounded receives."""

    def __init__(self, uri: str, api_key: str | None, connect_timeout: float, timeout: float):
        from openpi_client import websocket_client_policy

        box: queue.Queue = queue.Queue(1)

        def connect():
            try:
                box.put(websocket_client_policy.WebsocketClientPolicy(uri, api_key=api_key))
            except BaseException as e:  # noqa: BLE001 - handed to the waiting caller
                box.put(e)

        threading.Thread(target=connect, name="remote-connect", daemon=True).start()
        try:
            got = box.get(timeout=connect_timeout)
        except queue.Empty:
            raise TimeoutError(f"no connection within {connect_timeout} s") from None
        if isinstance(got, BaseException):
            raise got
        self.client = got
        # openpi-client 0.1.2 receives without a timeout: bound its connection's receive.
        self.connection = got._ws
        self.connection.recv = functools.partial(self.connection.recv, timeout=timeout)
        self.metadata = got.get_server_metadata()

    def infer(self, obs: dict) -> dict:
        return self.client.infer(obs)

    def close(self) -> None:
        try:
            self.connection.close()
        except Exception:  # noqa: BLE001, S110 - closing a broken connection
            pass


class RemotePolicy(Policy):
    """The actions of an openpi-protocol server; see the module docstring.

    Args:
      uri: ``ws://host:port`` (``host:port`` gets ``ws://``).
      keys: a preset name (``KEY_PRESETS``: "byovla", "libero", "droid"), a ``{image,
        prompt, fill}`` mapping or an ``ObservationKeys``.
      api_key: sent as ``Authorization: Api-Key <key>``.
      connections: most concurrent requests (1: one at a time).
      connect_timeout, request_timeout: seconds per connection attempt, per reply.
      retries: reconnections per request after a connection failure.
      backoff_s: the first wait before reconnecting (doubled each time).
      seeds: "auto" (send them when the metadata says the server honours them), True, False.
      deterministic: the server ignores noise (greedy decoding): the probe draws K = 1.
    """

    def __init__(
        self,
        uri: str,
        *,
        keys: str | Mapping[str, Any] | ObservationKeys = "byovla",
        api_key: str | None = None,
        connections: int = 4,
        connect_timeout: float = 10.0,
        request_timeout: float = 30.0,
        retries: int = 3,
        backoff_s: float = 0.2,
        seeds: str | bool = "auto",
        deterministic: bool = False,
    ):
        self.uri = uri if uri.startswith(("ws://", "wss://")) else f"ws://{uri}"
        self.keys = ObservationKeys.of(keys)
        if int(connections) < 1 or int(retries) < 0:
            raise ValueError(
                f"connections must be >= 1 and retries >= 0, got {connections}, {retries}"
            )
        if not (connect_timeout > 0 and request_timeout > 0 and backoff_s >= 0):
            raise ValueError("connect_timeout and request_timeout must be > 0, backoff_s >= 0")
        if seeds not in ("auto", True, False):
            raise ValueError(f"seeds must be 'auto', True or False, got {seeds!r}")
        self.api_key, self.connections = api_key, int(connections)
        self.connect_timeout, self.request_timeout = float(connect_timeout), float(request_timeout)
        self.retries, self.backoff_s = int(retries), float(backoff_s)
        self.deterministic = bool(deterministic)
        self.fields: dict[str, Any] = {}
        self._idle: queue.LifoQueue[_Link] = queue.LifoQueue()
        self._pool = concurrent.futures.ThreadPoolExecutor(self.connections, "remote-request")
        first = self._open()
        self.metadata: dict[str, Any] = dict(first.metadata)
        self._idle.put(first)
        self.seeded = honours_seeds(self.metadata) if seeds == "auto" else bool(seeds)
        self.shared_noise = self.seeded or self.deterministic
        size = self.metadata.get("image_size")
        self.image_size = tuple(int(s) for s in size) if size else None
        policy = self.metadata.get("policy")
        self.dataset = policy.get("dataset") if isinstance(policy, Mapping) else None

    # ------------------------------------------------------------------ connections

    def _open(self) -> _Link:
        """A new connection, retried with backoff; PolicyUnavailable when all tries fail."""
        return self._with_retries(lambda: self._new_link())

    def _new_link(self) -> _Link:
        return _Link(self.uri, self.api_key, self.connect_timeout, self.request_timeout)

    def _with_retries(self, attempt):
        t0, last = time.monotonic(), None
        for i in range(self.retries + 1):
            if i:
                time.sleep(self.backoff_s * 2 ** (i - 1))
            try:
                return attempt()
            except (RemoteError, PolicyUnavailable):
                raise
            except Exception as e:  # noqa: BLE001 - refused, reset, closed, handshake: retry
                last = e
        raise PolicyUnavailable(
            f"the policy server at {self.uri} is unavailable: {self.retries + 1} connection "
            f"attempts over {time.monotonic() - t0:.1f} s failed "
            f"(last: {type(last).__name__}: {last})"
        )

    def _one_request(self, obs: dict) -> np.ndarray:
        """f32[T, A]: one observation's reply, on an idle connection or a new one."""

        def attempt():
            try:
                link = self._idle.get_nowait()
            except queue.Empty:
                link = self._new_link()
            try:
                reply = link.infer(obs)
            except RuntimeError as e:  # the client's way of reporting an error text frame
                self._idle.put(link)
                raise RemoteError(f"the policy server at {self.uri} refused a request: {e}") from e
            except TimeoutError:
                link.close()
                raise PolicyUnavailable(
                    f"the policy server at {self.uri} did not answer within "
                    f"{self.request_timeout} s (request_timeout)"
                ) from None
            except BaseException:
                link.close()
                self._drop_idle()  # they are connections to the same (gone) server
                raise
            self._idle.put(link)
            return reply

        return self._actions(self._with_retries(attempt))

    def _actions(self, reply) -> np.ndarray:
        actions = reply.get("actions") if isinstance(reply, Mapping) else None
        if actions is None or np.ndim(actions) != 2:
            got = np.shape(actions) if actions is not None else "no 'actions'"
            raise RemoteError(
                f"the policy server at {self.uri} sent actions of shape {got}, not [T, A]"
            )
        return np.asarray(actions, np.float32)

    def _drop_idle(self) -> None:
        while True:
            try:
                self._idle.get_nowait().close()
            except queue.Empty:
                return

    def close(self) -> None:
        """Closes every idle connection and the request threads."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._drop_idle()

    # ------------------------------------------------------------------ the policy

    def observe_fields(self, fields: Mapping[str, Any]) -> None:
        """The robot's other inputs (state, other cameras) sent with every coming request,
        in place of the ``fill`` zeros of those keys."""
        self.fields = dict(fields)

    def requests(self, key: jax.Array, images: np.ndarray, instruction: str, num_samples: int):
        """The B * K observation maps of a call, row-major (row b, sample k)."""
        base = {**self.keys.zeros(), **self.fields, self.keys.prompt: instruction}
        seeds = request_seeds(key, num_samples) if self.seeded else None
        out = []
        for image in images:
            for k in range(num_samples):
                obs = {**base, self.keys.image: np.ascontiguousarray(image)}
                if seeds is not None:
                    obs.update(zip(SEED_KEYS, (True, int(seeds[k])), strict=True))
                out.append(obs)
        return out

    def sample_actions(self, key, images, instruction, num_samples):
        """f32[B, K, T, A]: the server's chunk for each row and sample (see the module
        docstring); PolicyUnavailable / RemoteError when the server fails."""
        images = np.asarray(check_images(images))
        num_samples = check_num_samples(num_samples)
        obs = self.requests(key, images, instruction, num_samples)
        if len(obs) == 1 or self.connections == 1:
            chunks = [self._one_request(o) for o in obs]
        else:
            chunks = list(self._pool.map(self._one_request, obs))
        if len({c.shape for c in chunks}) != 1:
            raise RemoteError(f"the policy server at {self.uri} sent chunks of different shapes")
        return np.stack(chunks).reshape(len(images), num_samples, *chunks[0].shape)
