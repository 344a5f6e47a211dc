"""The padding rules of every batched call: how many rows a batch of n runs as.

A compiled program has a fixed batch size, so a batch whose size changes from call to call
(regions per scene, episodes still running, robots connected) is padded up to one of a few
sizes, each compiled once. The padded rows repeat a real one (``pad_order``) and their
results are dropped. A row's bits can depend on the size of the batch it runs in (XLA may
round a row by its place in the batch), so each caller keeps its own rule:

    bucket_size(n, buckets)   the probe's regions, the frames of a batched BYOVLA step and the
                              removal analysis: the smallest bucket >= n, beyond the last one
                              multiples of ``BEYOND_LAST_BUCKET`` (None: exactly n)
    power_of_two(n)           the server's raw batch of robots: 1, 2, 4, 8, ...
    device_multiple(n, d, m)  the sweep: a multiple of the d devices, at least m
    exact(n)                  no padding (the kitchenette's episode batch)

``PadRule`` is any of them as a function n -> padded n; ``as_rule`` turns a bucket tuple
(or None) into one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

#: The probe's default buckets (``ProbeConfig.buckets``): scenes of up to six regions run
#: unpadded, larger ones compile once per bucket.
DEFAULT_BUCKETS: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 8, 10, 12, 16, 24, 32)
#: Beyond the last bucket, ``bucket_size`` pads to multiples of this.
BEYOND_LAST_BUCKET = 16
#: The colour search's default buckets (``RecolorConfig.search_buckets``): the searches of
#: one batched round, padded up (beyond the last: exactly that many).
SEARCH_BUCKETS: tuple[int, ...] = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64)
#: Coarse buckets (powers of two), for a run that compiles fewer programs (each program
#: family compiles once per bucket) at the price of up to twice the rows: the kitchenette's
#: v4 table pads the probe's regions and frames and the colour search's rounds to them (128:
#: the searches of 50 episodes' two surfaces).
COARSE_BUCKETS: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64, 128)

PadRule = Callable[[int], int]  # n >= 1 -> the padded size >= n


def bucket_size(n: int, buckets: Sequence[int] | None) -> int:
    """The smallest bucket >= n (beyond the last: multiples of 16); n itself for None."""
    if buckets is None:
        return n
    for b in buckets:
        if b >= n:
            return b
    return -(-n // BEYOND_LAST_BUCKET) * BEYOND_LAST_BUCKET


def check_buckets(buckets: Sequence[int], name: str = "buckets") -> tuple[int, ...]:
    """``buckets`` as a tuple of increasing positive ints (ValueError naming ``name``)."""
    b = tuple(int(x) for x in buckets)
    if not b or b[0] < 1 or any(x >= y for x, y in zip(b, b[1:], strict=False)):
        raise ValueError(f"{name} must be increasing positive ints, got {tuple(buckets)}")
    return b


def power_of_two(n: int) -> int:
    """The smallest power of two >= n (1 for n <= 1)."""
    return 1 << max(0, n - 1).bit_length()


def device_multiple(n: int, devices: int, at_least: int = 0) -> int:
    """The smallest multiple of ``devices`` >= n, or ``at_least`` if that is larger (a batch
    sharded over the devices, every batch of a run padded to one size)."""
    return max(-(-n // devices) * devices, at_least)


def exact(n: int) -> int:
    """n: no padding."""
    return n


def as_rule(rule: Sequence[int] | PadRule | None) -> PadRule:
    """A ``PadRule`` from a rule itself, a bucket tuple (``bucket_size``) or None (``exact``)."""
    if rule is None:
        return exact
    if callable(rule):
        return rule
    return functools.partial(bucket_size, buckets=tuple(rule))


def pad_order(n: int, padded: int) -> list[int]:
    """The row order of a batch of n padded to ``padded`` rows: 0..n-1, then copies of the
    last row (their results are dropped)."""
    if not 1 <= n <= padded:
        raise ValueError(f"cannot pad a batch of {n} to {padded} rows")
    return list(range(n)) + [n - 1] * (padded - n)
