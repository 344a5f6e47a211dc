"""Concurrent robots in one model step: the server's model worker and ``step_batch``.

    worker = ModelWorker(max_batch=8, max_wait_ms=5.0, open_sessions=lambda: n)
    future = worker.step(session, observation)    # -> the reply map (or its exception)
    future = worker.call(session.control, request)
    worker.close()

    replies = step_batch(sessions, observations)   # one reply map or exception per request

The worker is ONE thread that runs every session call, in arrival order. When it takes an
observation it gathers the other observations already waiting, and those that arrive within
``max_wait_ms`` (default ``DEFAULT_MAX_WAIT_MS``), into one batch of at most ``max_batch``
(default ``DEFAULT_MAX_BATCH``) requests; it stops waiting as soon as every open session has
a request in the batch, so one robot alone never waits. A session has one request in flight
at most (the protocol is request / reply), so a batch holds one step per session.

``step_batch`` runs one batch:

* raw policy, ``Session.batchable`` (a pure JAX sampler, no per-session frame history):
  the requests are grouped by prompt and image shape, and each group (one request too)
  goes through ONE call of the policy's pure sampler vmapped over rows
  (``batched.sample_rows``), row b with its own session's key ``step_key(seed, step)``
  (made for all rows in one program): each robot gets the actions it gets alone
  (``Session.step``), up to float rounding (XLA may round a row by its place in the batch:
  about 1e-6 here). Groups are padded to a power of two rows (``padding.power_of_two``,
  repeating the last) so few batch shapes compile.
* BYOVLA-wrapped sessions, any prompts: one batched BYOVLA step (``step.act_batch``, in
  ``_byovla_steps``): their probes in one policy call, their colour searches in one per
  round, their acts in one; each session's actions equal its own ``Session.step`` to float
  rounding (the same keys).
* everything else one by one through ``Session.step``: raw policies without a pure sampler
  (torch adapters) and Octo with ``window > 1`` (each session keeps its own frame history,
  which is part of the sampler's params).

A failing request (a bad seed, an internal error) fails alone: its slot holds the exception.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from byovla_jax import padding, xla
from byovla_jax.batched import sample_rows
from byovla_jax.serving.session import Session
from byovla_jax.serving.wire import Observation
from byovla_jax.step import act_batch

DEFAULT_MAX_BATCH = 8
DEFAULT_MAX_WAIT_MS = 5.0
_IDLE_POLL_S = 0.5  # the worker re-checks for close() this often when idle


# ----------------------------------------------------------------------------- one batch


@xla.jit
@jax.vmap
def _step_keys(seeds: jax.Array, steps: jax.Array) -> jax.Array:
    """key[B]: row b's ``step_key(seeds[b], steps[b])``, made in one program (no host
    dispatch per row)."""
    return jax.random.fold_in(jax.random.key(seeds), steps)  # = session.step_key


def _guarded(fn, *args):
    try:
        return fn(*args)
    except Exception as e:  # noqa: BLE001 - the request's own failure, reported to it alone
        return e


def _raw_group(sessions: Sequence[Session], observations: Sequence[Observation]) -> list:
    """One batched policy call for raw sessions that share a prompt and an image shape."""
    out: list[Any] = [None] * len(sessions)
    rows, news = [], []
    for i, (s, o) in enumerate(zip(sessions, observations, strict=True)):
        new = _guarded(s.begin_step, o)
        if isinstance(new, Exception):
            out[i] = new
            continue
        rows.append(i)
        news.append(new)
    if not rows:
        return out
    t0 = time.perf_counter()
    try:
        chunks = _sample_rows([sessions[i] for i in rows], [observations[i] for i in rows])
    except Exception as e:  # noqa: BLE001 - every row of the call failed with it
        for i in rows:
            out[i] = e
        return out
    timing = {"policy_ms": (time.perf_counter() - t0) * 1000, "batch_rows": len(rows)}
    for i, new, chunk in zip(rows, news, chunks, strict=True):
        o = observations[i]
        out[i] = _guarded(sessions[i].finish_step, o, new, chunk, o.image, None, timing)
    return out


def _sample_rows(sessions: Sequence[Session], observations: Sequence[Observation]) -> np.ndarray:
    """f32[B, T, A]: each session's chunk for its observation (one prompt), with its own
    step's key: ONE call of the policy's sampler vmapped over the rows
    (``batched.sample_rows``; B padded to a power of two, one row alone included)."""
    episodes = [s.episode for s in sessions]
    seeds = np.asarray([e.seed for e in episodes], np.uint32)
    steps = np.asarray([e.step for e in episodes], np.uint32)
    keys = _step_keys(*jax.device_put((seeds, steps)))  # explicitly, as every policy call
    images = np.stack([o.image for o in observations])
    prompts = [o.prompt for o in observations]
    rows = sample_rows(
        sessions[0].policy, keys, images, prompts, 1, padding.power_of_two, vmap_single=True
    )
    return rows[:, 0]


def _byovla_steps(sessions: Sequence[Session], observations: Sequence[Observation]) -> list:
    """BYOVLA-wrapped sessions in one batched BYOVLA step (``step.act_batch``: their probes
    in one policy call, their colour searches in one per round, their acts in one), each
    with its own key, prompt and regions; the other unbatchable sessions one by one."""
    out: list[Any] = [None] * len(sessions)
    wrapped = []
    for i, (s, o) in enumerate(zip(sessions, observations, strict=True)):
        if s.wrapper is None or len(sessions) == 1:
            out[i] = _guarded(s.step, o)
            continue
        new = _guarded(s.begin_step, o)
        if isinstance(new, Exception):
            out[i] = new
        else:
            wrapped.append((i, new))
    if not wrapped:
        return out
    t0 = time.perf_counter()
    try:
        steps = act_batch(
            [sessions[i].wrapper for i, _ in wrapped],
            [sessions[i].key() for i, _ in wrapped],
            [Session.frame(observations[i]) for i, _ in wrapped],
            [observations[i].prompt for i, _ in wrapped],
            1,
        )
    except Exception as e:  # noqa: BLE001 - every episode of the step failed with it
        for i, _ in wrapped:
            out[i] = e
        return out
    timing = {"policy_ms": (time.perf_counter() - t0) * 1000, "batch_rows": len(wrapped)}
    for (i, new), (actions, edited, rep) in zip(wrapped, steps, strict=True):
        s, o = sessions[i], observations[i]
        report = _guarded(s.byovla_report, o, rep)
        if isinstance(report, Exception):
            out[i] = report
        else:
            out[i] = _guarded(s.finish_step, o, new, actions[0], edited, report, timing)
    return out


def step_batch(sessions: Sequence[Session], observations: Sequence[Observation]) -> list:
    """Steps ``sessions[i]`` on ``observations[i]`` (distinct sessions); returns one reply map
    or exception per request, in order. See the module docstring for what is batched."""
    if len(sessions) != len(observations):
        raise ValueError(f"{len(sessions)} sessions for {len(observations)} observations")
    if len({id(s) for s in sessions}) != len(sessions):
        raise ValueError("a batch holds one request per session")
    out: list[Any] = [None] * len(sessions)
    groups: dict[tuple, list[int]] = collections.defaultdict(list)
    alone = []
    for i, (s, o) in enumerate(zip(sessions, observations, strict=True)):
        if s.batchable:
            groups[(o.prompt, o.image.shape)].append(i)
        else:
            alone.append(i)
    for idx in groups.values():  # a group of one too: one robot gets the same program
        group = _raw_group([sessions[i] for i in idx], [observations[i] for i in idx])
        for i, reply in zip(idx, group, strict=True):
            out[i] = reply
    alone.sort()
    stepped = _byovla_steps([sessions[i] for i in alone], [observations[i] for i in alone])
    for i, reply in zip(alone, stepped, strict=True):
        out[i] = reply
    return out


# ----------------------------------------------------------------------------- the worker


@dataclasses.dataclass
class _Call:
    fn: Callable
    args: tuple
    future: concurrent.futures.Future
    queued: float = 0.0  # perf_counter when it was queued


@dataclasses.dataclass
class _Step:
    session: Session
    observation: Observation
    future: concurrent.futures.Future
    queued: float = 0.0


class ModelWorker:
    """The one thread of all model work; see the module docstring."""

    def __init__(
        self,
        max_batch: int = DEFAULT_MAX_BATCH,
        max_wait_ms: float = DEFAULT_MAX_WAIT_MS,
        open_sessions: Callable[[], int] = lambda: 1,
    ):
        if isinstance(max_batch, bool) or int(max_batch) != max_batch or max_batch < 1:
            raise ValueError(f"max_batch must be an int >= 1, got {max_batch!r}")
        if not 0 <= float(max_wait_ms) <= 1000:
            raise ValueError(f"max_wait_ms must be in [0, 1000], got {max_wait_ms!r}")
        self.max_batch, self.max_wait_ms = int(max_batch), float(max_wait_ms)
        self._open_sessions = open_sessions
        self._queue: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self._batches: collections.Counter = collections.Counter()
        self._thread = threading.Thread(target=self._loop, name="byovla-model", daemon=True)
        self._thread.start()

    @property
    def batches(self) -> dict[int, int]:
        """Batch size -> how many batches of that size ran."""
        with self._cond:
            return dict(sorted(self._batches.items()))

    def call(self, fn: Callable, *args) -> concurrent.futures.Future:
        """Runs ``fn(*args)`` on the worker, alone, in arrival order."""
        return self._put(_Call(fn, args, concurrent.futures.Future()))

    def step(self, session: Session, observation: Observation) -> concurrent.futures.Future:
        """Steps ``session`` on ``observation`` in the next batch; the future's result is the
        reply map with ``server_timing["queue_ms"]`` and ``["batch"]`` set."""
        return self._put(_Step(session, observation, concurrent.futures.Future()))

    def _put(self, item):
        with self._cond:
            if self._closed:
                raise RuntimeError("the model worker is closed")
            item.queued = time.perf_counter()
            self._queue.append(item)
            self._cond.notify_all()
        return item.future

    def close(self, timeout: float = 30.0) -> None:
        """Cancels what waits, lets the running batch finish and joins the thread."""
        with self._cond:
            self._closed = True
            while self._queue:
                self._queue.popleft().future.cancel()
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError(f"the model worker did not stop within {timeout} s")

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait(_IDLE_POLL_S)
                if self._closed:
                    return
                item = self._queue.popleft()
                work = self._gather(item) if isinstance(item, _Step) else item
            if isinstance(work, _Call):
                if work.future.set_running_or_notify_cancel():
                    _resolve(work.future, _guarded(work.fn, *work.args))
            else:
                self._run(work)
            item = work = None  # hold no session while idle (a closed one must be freed)

    def _gather(self, first: _Step) -> list[_Step]:
        """``first`` and the steps that wait or arrive within ``max_wait_ms`` (lock held)."""
        batch = [first]
        deadline = time.perf_counter() + self.max_wait_ms / 1000
        while True:
            for item in [x for x in self._queue if isinstance(x, _Step)]:
                if len(batch) == self.max_batch:
                    break
                self._queue.remove(item)
                batch.append(item)
            left = deadline - time.perf_counter()
            if len(batch) >= min(self.max_batch, max(1, self._open_sessions())) or left <= 0:
                return batch
            if self._closed:
                return batch
            self._cond.wait(left)

    def _run(self, batch: list[_Step]) -> None:
        live = [s for s in batch if s.future.set_running_or_notify_cancel()]
        with self._cond:
            self._batches[len(live)] += 1
        t0 = time.perf_counter()
        try:
            replies = step_batch([s.session for s in live], [s.observation for s in live])
        except Exception as e:  # noqa: BLE001 - a bug in the batch: every request hears it
            replies = [e] * len(live)
        for s, reply in zip(live, replies, strict=True):
            if isinstance(reply, dict):
                reply["server_timing"]["queue_ms"] = (t0 - s.queued) * 1000
                reply["server_timing"]["batch"] = len(live)
            _resolve(s.future, reply)


def _resolve(future: concurrent.futures.Future, result) -> None:
    if isinstance(result, BaseException):
        future.set_exception(result)
    else:
        future.set_result(result)
