"""What the server serves (``ServedPolicy``) and the state each connection owns (``Session``).

    served = ServedPolicy(policy, "kitchenette", byovla=ByovlaSpec(config, "client_regions"))
    session = served.new_session()          # one per connection
    session.step(observation) -> reply      # {"actions": f32[T, A], "byovla": report, ...}
    session.control(request)  -> ack        # {"__ack__": "episode_start", ...}

Episodes. A session starts its first episode with its first observation; a new episode also
starts on ``{"__ctrl__": "episode_start"}`` (newer openpi clients) or on an observation with
``episode_start: True`` (the 0.1.2 client has no control methods). Starting an episode
resets the BYOVLA wrapper (decisions, frame index; the VLM query and the first-frame probe
happen again), its localizer and the session's copy of the policy.

Randomness. An episode has a seed (sent with its start, else the server's default); step t
uses ``step_key(seed, t) = fold_in(key(seed), t)``, given to ``Byovla.act`` (which splits it
into the edit and the action keys) or to ``policy.sample_actions`` without BYOVLA. The same
seed and frames give the same actions as an in-process ``Byovla.act`` loop with those keys.

Isolation. Each session holds ``copy.copy(policy)`` (shared weights and caches, its own
episode state such as Octo's frame history), its own localizer and its own ``Byovla``.
Sessions are not thread safe: the server runs every session call on its one model worker.

Batching. ``step`` is ``begin_step`` (episode fields, the key), the policy, ``finish_step``
(the reply); ``batching.step_batch`` runs the policy of several raw sessions in one call
between the two (``batchable``: a pure sampler and no per-session frame history).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from typing import Any

import jax
import numpy as np

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors.base import OBJECT_EDITORS, BackgroundEditor, ObjectEditor
from byovla_jax.editors.recolor import BACKGROUND_EDITORS
from byovla_jax.factory import LOCALIZERS, create_localizer
from byovla_jax.localize.base import Localizer
from byovla_jax.localize.client_regions import ClientRegionsLocalizer
from byovla_jax.policies.base import Policy
from byovla_jax.serving import wire
from byovla_jax.serving.wire import Observation, ProtocolError
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec
from byovla_jax.types import annotate


def step_key(seed: int, step: int) -> jax.Array:
    """The key of frame ``step`` of an episode with ``seed``."""
    return jax.random.fold_in(jax.random.key(seed), step)


REGIONS_FORMAT = "list of {name: str, kind: 'object'|'background', mask: bool or uint8 0/1 [H, W]}"


def _needs_frame_info(factory: Any) -> bool:
    """True for a part (a registered class or factory) that reads what a frame carries in
    process (a simulator's state, true regions), which a frame that arrives over the network
    does not carry."""
    # A part that reads frame info is registered as its class, which declares it (the
    # contracts' base classes default to False); a factory function builds a part that
    # does not.
    contracts = (Localizer, ObjectEditor, BackgroundEditor)
    return isinstance(factory, type) and issubclass(factory, contracts) and factory.needs_frame_info


@dataclasses.dataclass(frozen=True)
class ByovlaSpec:
    """How the served policy is wrapped: Algorithm 1's settings (``ByovlaConfig``, which
    names the selector and the editors) and the localizer each connection builds; the
    serving side of a ``RunSpec`` (``ByovlaSpec.of(run_spec)``, ``spec.run_spec(policy)``).

    Attributes:
      config: a ``ByovlaConfig`` (a ``to_dict`` mapping or ConfigDict is accepted).
      localizer: a name in ``factory.LOCALIZERS`` and its options, as a ``PartSpec`` (a
        name or a ``{name, options}`` mapping is accepted); default ``client_regions``: the
        regions the robot sends with each observation.

    Raises:
      KeyError: an unknown localizer or editor name.
      ValueError: a part that reads what a frame carries in process (its class declares
        ``needs_frame_info = True``, e.g. a simulator's oracle): a server's frames carry
        only what the robot sends, so the robot sends the regions instead.
    """

    config: ByovlaConfig = ByovlaConfig()
    localizer: PartSpec = PartSpec(ClientRegionsLocalizer.name)

    def __post_init__(self):
        if not isinstance(self.config, ByovlaConfig):
            object.__setattr__(self, "config", ByovlaConfig.from_dict(self.config))
        object.__setattr__(self, "localizer", PartSpec.of(self.localizer, "localizer"))
        parts = (
            ("localizer", self.localizer, LOCALIZERS),
            ("object editor", self.config.object_editor, OBJECT_EDITORS),
            ("background editor", self.config.background_editor, BACKGROUND_EDITORS),
        )
        for what, part, registry in parts:  # an unknown name fails now, with the known ones
            if _needs_frame_info(registry.get(part.name)):
                raise ValueError(
                    f"the {what} {part.name!r} reads what the frame carries in process "
                    "(needs_frame_info, e.g. a simulator's state), which a served frame does "
                    "not carry: let the robot send its regions with each observation (the "
                    "default localizer, client_regions, reads them)"
                )

    @classmethod
    def of(cls, spec: RunSpec) -> ByovlaSpec | None:
        """The wrapping of a ``RunSpec`` (None when it runs the raw policy)."""
        return None if spec.byovla is None else cls(spec.byovla, spec.localizer)

    def run_spec(self, policy: PartSpec | str) -> RunSpec:
        """The ``RunSpec`` of ``policy`` wrapped with these settings."""
        return RunSpec(policy, self.localizer, self.config)

    def new_localizer(self) -> Localizer:
        """A fresh localizer (one per connection): ``factory.create_localizer``."""
        return create_localizer(self.localizer.name, **self.localizer.kwargs)

    def wrap(self, policy: Policy, localizer: Localizer | None = None) -> Byovla:
        """``Byovla`` around ``policy`` with ``localizer`` (default: ``new_localizer()``)."""
        return Byovla(policy, self.new_localizer() if localizer is None else localizer, self.config)

    def metadata(self) -> dict[str, Any]:
        """What the server announces: the config (``to_dict``), the localizer, the regions'
        key and format. ``spec_from_metadata`` reads it back."""
        return {
            "enabled": True,
            "config": self.config.to_dict(),
            "localizer": self.localizer.to_dict(),
            "regions_key": wire.REGIONS,
            "regions_format": REGIONS_FORMAT,
        }


def spec_from_metadata(meta: dict) -> ByovlaSpec | None:
    """The server's BYOVLA settings from its metadata's ``byovla`` entry (None: disabled).
    A caller that localizes in process (the simulator oracle) passes its own localizer to
    ``wrap``."""
    if not meta.get("enabled"):
        return None
    return ByovlaSpec(ByovlaConfig.from_dict(meta["config"]), meta["localizer"])


def _image_size(policy: Policy) -> tuple[int, int]:
    """The frame size the server announces: the policy's ``image_size`` (224 when it takes any)."""
    size = 224 if policy.image_size is None else policy.image_size
    return (int(size), int(size)) if np.ndim(size) == 0 else tuple(int(s) for s in size)[:2]


def _has_history(policy: Policy) -> bool:
    """True for a policy that keeps frames between steps (Octo with ``window > 1``)."""
    return int(policy.window) > 1


class ServedPolicy:
    """A policy (optionally wrapped in BYOVLA) and the settings the server announces.

    Args:
      policy: any ``Policy``.
      name: what the metadata calls it ("kitchenette", "octo", ...).
      byovla: wrap in BYOVLA with these settings (None: serve the raw policy).
      image_key: the observation key of the camera image.
      seed: the seed of an episode whose start does not send one.
      info: extra metadata about the policy (checkpoint, dataset, ...).
      fresh_noise: ignore the seeds requests send and draw each episode's seed at random,
        so every request gets fresh noise (what a stock openpi server does; a client's
        handling of such a server can be tested against this one).
    """

    def __init__(
        self,
        policy: Policy,
        name: str,
        *,
        byovla: ByovlaSpec | None = None,
        image_key: str = wire.OBS_IMAGE,
        seed: int = 0,
        info: dict[str, Any] | None = None,
        fresh_noise: bool = False,
    ):
        if not isinstance(policy, Policy):
            raise ValueError(f"policy must be a Policy, got {type(policy).__name__}")
        self.policy, self.name, self.byovla = policy, name, byovla
        self.image_key = image_key
        self.seed = wire.parse_seed(seed, "seed")
        self.info = dict(info or {})
        self.fresh_noise = bool(fresh_noise)
        self._rng = np.random.default_rng()  # fresh_noise's seeds (OS entropy)
        self.image_size = _image_size(policy)
        # Raw steps of several sessions share one call where it is correct (batching.py).
        self.batchable = not _has_history(policy) and policy.pure_sampler("warm up", 1) is not None
        # One call on a black frame: the action shape of any policy (and a compiled sampler).
        dummy = np.zeros((1, *self.image_size, 3), np.uint8)
        out = np.asarray(policy.sample_actions(jax.random.key(0), dummy, "warm up", 1))
        self.action_shape = tuple(int(s) for s in out.shape[2:])
        policy.reset()

    def metadata(self) -> dict[str, Any]:
        """What the server announces: the policy, the image key and size, the action
        shape and dtype, BYOVLA's settings, how episodes start and the reply's keys."""
        h, w = self.image_size
        return {
            "server": "byovla-jax",
            "protocol_version": wire.PROTOCOL_VERSION,
            "policy": {"name": self.name, "class": type(self.policy).__name__, **self.info},
            "image_keys": {
                self.image_key: {
                    "shape": [h, w, 3],
                    "dtype": "uint8",
                    "required": True,
                    "note": "primary camera RGB; other sizes are resized by the policy",
                }
            },
            "image_size": [h, w],
            "prompt_key": wire.PROMPT,
            "action_shape": list(self.action_shape),
            "action_dtype": "float32",
            "byovla": self.byovla.metadata() if self.byovla else {"enabled": False},
            "episode": {
                "starts_on": [
                    "a new connection",
                    f"{{'{wire.CTRL}': '{wire.EPISODE_START_CTRL}'}}",
                    f"an observation with '{wire.EPISODE_START}': True",
                ],
                "flag_key": wire.EPISODE_START,
                "seed_key": wire.SEED,
                "honours_seeds": not self.fresh_noise,
                "default_seed": None if self.fresh_noise else self.seed,
                "seed_range": list(wire.SEED_RANGE),
                "step_key": "fold_in(key(seed), step)",
                "ctrl": [wire.EPISODE_START_CTRL, wire.EPISODE_END_CTRL],
            },
            "reply_keys": ["actions", "byovla", "episode", "server_timing"],
        }

    def new_session(self) -> Session:
        """A fresh connection's state (its own policy copy, localizer and wrapper)."""
        return Session(self)

    def episode_seed(self, requested: int | None) -> int:
        """The seed of a new episode: ``requested``, else the default (with ``fresh_noise``:
        a random one, whatever was requested)."""
        if self.fresh_noise:
            return int(self._rng.integers(*wire.SEED_RANGE))
        return self.seed if requested is None else requested


@dataclasses.dataclass
class _Episode:
    id: int
    seed: int
    step: int = 0
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {"id": self.id, "seed": self.seed, "steps": self.step, **self.info}


def _plain(x):
    """JSON-able copy (numpy scalars and arrays become numbers and lists)."""
    return json.loads(
        json.dumps(x, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v))
    )


class Session:
    """One connection's episode state; see the module docstring."""

    def __init__(self, served: ServedPolicy):
        self.served = served
        self.policy = copy.copy(served.policy)  # own episode state, shared weights
        self.localizer = None
        self.wrapper = None
        if served.byovla is not None:
            self.localizer = served.byovla.new_localizer()
            self.wrapper = served.byovla.wrap(self.policy, self.localizer)
        self.episode: _Episode | None = None
        self.episodes = 0
        self.steps = 0

    # ------------------------------------------------------------------ episodes

    def start_episode(self, seed: int | None = None, info: dict | None = None) -> dict:
        """Resets the wrapper (or the raw policy) and starts an episode with ``seed`` (None:
        the server's default) and the client's ``info``; returns the episode's summary."""
        if self.wrapper is not None:
            self.wrapper.reset()  # resets the localizer and the policy too
        else:
            self.policy.reset()
        seed = self.served.episode_seed(seed)
        self.episode = _Episode(self.episodes, seed, info=dict(info or {}))
        self.episodes += 1
        return self.episode.summary()

    def end_episode(self, success: Any = None) -> dict | None:
        """Ends the episode in progress; its summary (with ``success`` if given), or None
        when none is in progress."""
        if self.episode is None:
            return None
        out = self.episode.summary()
        if success is not None:
            out["success"] = success
        self.episode = None
        return out

    def control(self, request: dict) -> dict:
        """Answers a control message the way the newer openpi clients expect (an ack map)."""
        name = request[wire.CTRL]
        if name == wire.EPISODE_START_CTRL:
            extra = request.get("__extra__")
            extra = extra if isinstance(extra, dict) else {}
            seed = request.get(wire.SEED, extra.get(wire.SEED))
            seed = wire.parse_seed(seed)
            info = {
                k.strip("_"): _plain(request[k])
                for k in ("__experiment__", "__task__", "__episode_id__", "__episode_name__")
                if k in request
            }
            return {wire.ACK: name, "episode": self.start_episode(seed, info)}
        if name == wire.EPISODE_END_CTRL:
            ended = self.end_episode(_plain(request.get("__success__")))
            return {wire.ACK: name, "episode": ended}
        return {wire.ACK: "ignored", wire.CTRL: _plain(name), "why": "unknown control"}

    # ------------------------------------------------------------------ one step

    @property
    def batchable(self) -> bool:
        """True when this session's steps may share one batched policy call with other
        sessions' (``batching.step_batch``): a raw policy with a pure sampler and no
        per-session frame history."""
        return self.wrapper is None and self.served.batchable

    def begin_step(self, obs: Observation) -> bool:
        """Checks the observation's episode fields, starts an episode where it asks (or at
        the first frame); returns whether the episode is new (the step's key is
        ``step_key(episode.seed, episode.step)``)."""
        new = self.episode is None or obs.episode_start
        self.policy.observe_fields(obs.fields)  # a served policy forwards them (remote)
        mismatch = not new and obs.seed is not None and obs.seed != self.episode.seed
        if mismatch and not self.served.fresh_noise:  # with fresh noise, seeds are ignored
            raise ProtocolError(
                f"'{wire.SEED}' {obs.seed} differs from this episode's seed "
                f"{self.episode.seed}; a seed is set at an episode's start only "
                f"(send '{wire.EPISODE_START}': True with it)"
            )
        if new:
            self.start_episode(obs.seed)
        return new

    def step(self, obs: Observation) -> dict:
        """Runs the policy (through BYOVLA) on one observation; returns the reply map."""
        new = self.begin_step(obs)
        t0 = time.perf_counter()
        key = self.key()
        report = None
        if self.wrapper is not None:
            actions, edited, rep = self.wrapper.act(key, self.frame(obs), obs.prompt, 1)
            chunk, report = actions[0], self.byovla_report(obs, rep)
        else:
            chunk = np.asarray(self.policy.sample_actions(key, obs.image[None], obs.prompt, 1))
            chunk, edited = chunk[0, 0], obs.image
        timing = {"policy_ms": (time.perf_counter() - t0) * 1000, "batch_rows": 1}
        return self.finish_step(obs, new, chunk, edited, report, timing)

    def key(self) -> jax.Array:
        """This step's key: ``step_key(episode.seed, episode.step)``."""
        return step_key(self.episode.seed, self.episode.step)

    @staticmethod
    def frame(obs: Observation):
        """The observation's image, carrying its regions (for ``client_regions``)."""
        return annotate(obs.image, regions=obs.regions)

    def byovla_report(self, obs: Observation, rep) -> dict:
        """The reply's "byovla" map of a wrapped step's ``ProbeReport``."""
        if obs.regions is not None and not isinstance(self.localizer, ClientRegionsLocalizer):
            rep.notes.append(
                f"the observation's regions were ignored: this server localizes with "
                f"{self.served.byovla.localizer.name!r}"
            )
        report = _plain(rep.to_dict())
        report["edited"] = rep.edited_names
        return report

    def finish_step(self, obs: Observation, new: bool, chunk, edited, report, timing) -> dict:
        """The reply of a step whose actions are ``chunk`` f32[T, A] (the frame acted on:
        ``edited``); advances the episode."""
        self.policy.observe(edited)  # a policy with a frame history keeps it (Octo window > 1)
        ep = self.episode
        reply = {
            "actions": np.ascontiguousarray(chunk, np.float32),
            "byovla": report,
            "episode": {"id": ep.id, "step": ep.step, "seed": ep.seed, "new": bool(new)},
            "server_timing": dict(timing),
        }
        if obs.return_edited:
            reply["edited_image"] = np.ascontiguousarray(edited, np.uint8)
        ep.step += 1
        self.steps += 1
        return reply
