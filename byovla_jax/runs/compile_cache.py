"""JAX's persistent compilation cache for a job, and a count of the programs it compiles.

    enable("outputs/jax_compilation_cache")     every program compiled from now on is
                                                stored there, and read back by later runs
    counter = CompileCounter().start()
    ...
    counter.summary()   "287 programs compiled, 370 s backend compile (212 from the
                         persistent cache, 75 by XLA)"
    counter.by_name()   {"jit(over_frames)": (200, 310.2), ...}: programs and seconds per
                        jitted function, the most expensive first

The cache keeps every program (no minimum compile time or size): a job's many small
programs are what a warm start saves. ``CompileCounter`` listens to JAX's monitoring
events: a program lowered and handed to the backend (``/jax/core/compile/
backend_compile_duration``: one per compiled program, from the cache or not, with its
seconds and the jitted function's name) and the persistent cache's hits
(``/jax/compilation_cache/cache_hits``).
"""

from __future__ import annotations

import collections
import pathlib

import jax
import jax.monitoring

DEFAULT_DIR = "outputs/jax_compilation_cache"
_PROGRAM_EVENT = "/jax/core/compile/backend_compile_duration"
_HIT_EVENT = "/jax/compilation_cache/cache_hits"


def enable(path) -> pathlib.Path:
    """Turns JAX's persistent compilation cache on in ``path`` (created), caching every
    program; returns the folder. Call it before the job's first compile."""
    folder = pathlib.Path(path).expanduser().resolve()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


class CompileCounter:
    """Counts the programs compiled, their backend seconds (per jitted function's name) and
    the persistent cache's hits while started."""

    def __init__(self):
        self.programs = 0
        self.seconds = 0.0  # backend compile (or cache read) wall seconds, all programs
        self.cache_hits = 0
        self._names: dict[str, list] = collections.defaultdict(lambda: [0, 0.0])
        self._on = False

    def _duration(self, event: str, duration: float, **kwargs) -> None:
        if self._on and event == _PROGRAM_EVENT:
            self.programs += 1
            self.seconds += duration
            entry = self._names[str(kwargs.get("fun_name", "?"))]
            entry[0] += 1
            entry[1] += duration

    def _event(self, event: str, **kwargs) -> None:
        if self._on and event == _HIT_EVENT:
            self.cache_hits += 1

    def start(self) -> CompileCounter:
        """Starts counting (JAX's listeners stay registered; ``stop`` silences them)."""
        if not self._on:
            jax.monitoring.register_event_duration_secs_listener(self._duration)
            jax.monitoring.register_event_listener(self._event)
            self._on = True
        return self

    def stop(self) -> None:
        """Stops counting and unregisters the listeners."""
        if self._on:
            jax.monitoring.unregister_event_duration_listener(self._duration)
            jax.monitoring.unregister_event_listener(self._event)
            self._on = False

    def by_name(self) -> dict[str, tuple[int, float]]:
        """{jitted function's name: (programs, backend seconds)}, the most seconds first."""
        items = sorted(self._names.items(), key=lambda kv: -kv[1][1])
        return {name: (n, s) for name, (n, s) in items}

    def summary(self, top: int = 0) -> str:
        """The count in words; ``top`` > 0 adds a line per most expensive function name."""
        xla = self.programs - self.cache_hits
        text = (
            f"{self.programs} programs compiled, {self.seconds:.0f} s backend compile "
            f"({self.cache_hits} from the persistent cache, {xla} by XLA)"
        )
        for name, (n, s) in list(self.by_name().items())[:top]:
            text += f"\n  {n:4d} programs {s:7.1f} s  {name}"
        return text
