"""The robot's side of a policy that is briefly unavailable: resend, with bounded waits.

    retry = Retry(total_s=60)                        # 0: no retries
    reply = infer(client, obs, retry, what="call 3")  # client: a WebsocketClientPolicy

A middlebox whose upstream policy server is gone answers a text frame that contains
``wire.UNAVAILABLE`` ("the policy is unavailable"); its episode has not advanced, so the
robot sends the same observation again. :func:`infer` does that: it waits ``first_s``,
doubling up to ``max_s``, until ``total_s`` have passed since the first try, and prints one
line per failure.
When the policy is still unavailable after ``total_s`` it raises ``PolicyUnavailable``; any
other error (a bad request, a closed connection) is raised at once, unchanged.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from typing import Any

from byovla_jax.policies.base import PolicyUnavailable
from byovla_jax.serving import wire


@dataclasses.dataclass(frozen=True)
class Retry:
    """How long a robot keeps resending an observation while the policy is unavailable.

    Attributes:
      total_s: seconds after the first try to keep resending (0: the first error is final).
      first_s: seconds before the first resend; each later wait doubles, up to ``max_s``.
      max_s: the longest single wait, seconds.
    """

    total_s: float = 60.0
    first_s: float = 0.5
    max_s: float = 5.0

    def __post_init__(self):
        if not (self.total_s >= 0 and self.first_s > 0 and self.max_s >= self.first_s):
            raise ValueError(
                f"need total_s >= 0 and 0 < first_s <= max_s, got {self.total_s}, "
                f"{self.first_s}, {self.max_s}"
            )


def is_unavailable(error: BaseException) -> bool:
    """Whether ``error`` is a server's reply that its policy is unavailable (openpi's client
    raises ``RuntimeError`` with the text frame)."""
    return isinstance(error, RuntimeError) and wire.UNAVAILABLE in str(error)


def one_line(text: str, limit: int = 400) -> str:
    """``text`` on one line (whitespace runs become one space), cut to ``limit`` chars."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def infer(
    client,
    obs: Mapping[str, Any],
    retry: Retry,
    *,
    what: str = "request",
    say: Callable[[str], None] = print,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> dict:
    """``client.infer(obs)``, resent while the server says the policy is unavailable.

    Args:
      client: anything with openpi's ``infer(obs) -> dict`` (a ``WebsocketClientPolicy``).
      obs: the observation, sent unchanged every time.
      retry: the waits: ``first_s``, doubling up to ``max_s``, none past ``total_s`` after
        the first try (the tries' own time counts).
      what: names the request in the printed lines ("call 3").
      say: prints one line per failure.
      sleep, clock: waiting and the monotonic time in seconds.

    Returns:
      The first reply.

    Raises:
      PolicyUnavailable: the policy was still unavailable ``retry.total_s`` after the first try.
      Exception: any other error of ``client.infer``, at once.
    """
    t0 = clock()
    deadline, wait, tries = t0 + retry.total_s, retry.first_s, 0
    while True:
        tries += 1
        try:
            return client.infer(obs)
        except RuntimeError as e:
            if not is_unavailable(e):
                raise
            error = one_line(e)
        left = deadline - clock()
        if left <= 0:
            break
        pause = min(wait, left)
        say(
            f"{what}: the policy is unavailable (try {tries}, {clock() - t0:.1f} of "
            f"{retry.total_s:g} s); resending in {pause:.1f} s: {error}"
        )
        sleep(pause)
        wait = min(2 * wait, retry.max_s)
    raise PolicyUnavailable(
        f"{what}: the policy was still unavailable after {tries} tries over "
        f"{clock() - t0:.1f} s (retry budget {retry.total_s:g} s): {error}"
    )
