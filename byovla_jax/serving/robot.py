"""A simulated robot driven through a policy server, or the same episode in process.

    result = run_episode(robot, remote_actor(client, seed, retry))     # over the network
    result = run_episode(robot, in_process_actor(spec, policy, seed))  # BYOVLA here
    print(result.outcome())

A robot (``kitchenette.robot.KitchenetteRobot``, ``libero.robot.LiberoRobot``) has

    instruction, max_steps, steps, success, done
    frame()        the camera image now, carrying the simulator's truth (its oracle reads it)
    observation()  what it sends a server: {"observation/image", "prompt", "regions", ...}
    execute(a)     runs a chunk f32[T, A] open loop (stops at success or its horizon)
    localizer()    a fresh oracle localizer for the in-process episode
    measures()     {name: float} the outcome line reports beside success and steps

The two actors differ only in where the policy runs, so an episode through a server and
the one in process with the same seed are comparable action for action: the server's step
keys are ``session.step_key(seed, t)``, and the in-process actor uses the same.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
import types

import numpy as np

from byovla_jax.policies.base import PolicyUnavailable
from byovla_jax.serving import retry as retrying
from byovla_jax.serving import wire
from byovla_jax.serving.session import ByovlaSpec, step_key


@dataclasses.dataclass
class EpisodeResult:
    """One episode of :func:`run_episode`.

    Attributes:
      actions: f32[calls, T, A], the chunk of each actor call (the last may stop part-way).
      success: whether the robot's task succeeded.
      steps: control steps executed.
      reports: per call, the BYOVLA report dict (or None).
      measures: the robot's final measures (``robot.measures()``), e.g. a distance in cm.
    """

    actions: np.ndarray
    success: bool
    steps: int
    reports: list
    measures: dict = dataclasses.field(default_factory=dict)

    def outcome(self) -> str:
        """The one-line summary a robot client prints (success, steps, calls, measures)."""
        extra = "".join(f" {k}={v:.3f}" for k, v in self.measures.items())
        calls = len(self.actions)
        return f"outcome: success={self.success} steps={self.steps} calls={calls}{extra}"

    def edited(self) -> list[str]:
        """The names of every region BYOVLA edited in the episode, sorted."""
        return sorted({n for r in self.reports if r for n in r.get("edited", [])})


def run_episode(robot, actor) -> EpisodeResult:
    """Closed loop: ``actor(t, robot) -> (actions f32[T, A], report)`` until the robot is
    done (every call executes at least one action, so at most ``max_steps`` calls)."""
    chunks, reports = [], []
    for t in range(robot.max_steps):
        if robot.done:
            break
        actions, report = actor(t, robot)
        actions = np.asarray(actions, np.float32)
        chunks.append(actions)
        reports.append(report)
        robot.execute(actions)
    return EpisodeResult(np.stack(chunks), robot.success, robot.steps, reports, robot.measures())


def execute_chunk(robot, actions, step, period_s: float = 0.0) -> None:
    """Runs a chunk f32[T, 7] open loop on ``robot``: ``step(action)`` per action until the
    robot is done, each step taking at least ``period_s`` s (a real robot's pace).

    Raises:
      ValueError: the chunk is not [T, 7].
    """
    actions = np.asarray(actions, np.float32)
    if actions.ndim != 2 or actions.shape[1] != 7:
        raise ValueError(f"expected an action chunk [T, 7], got shape {actions.shape}")
    for a in actions:
        if robot.done:
            return
        t0 = time.monotonic()
        step(a)
        if period_s:
            time.sleep(max(0.0, period_s - (time.monotonic() - t0)))


def remote_actor(client, seed: int, retry: retrying.Retry | None = None, say=print):
    """Each step through an openpi client; the first observation starts the episode. With
    ``retry``, a step the server could not answer because its policy is unavailable is sent
    again (``serving.retry.infer``, one line to ``say`` per failure); without, the client's
    error is raised."""

    def act(t: int, robot):
        obs = robot.observation()
        if t == 0:
            obs[wire.EPISODE_START], obs[wire.SEED] = True, seed
        if retry is None:
            reply = client.infer(obs)
        else:
            reply = retrying.infer(client, obs, retry, what=f"call {t}", say=say)
        return reply["actions"], reply.get("byovla")

    return act


def in_process_actor(spec: ByovlaSpec | None, policy, seed: int):
    """The same episode without a server: the raw policy (``spec`` None), or ``Byovla``
    with the robot's oracle localizer, which reads the truth each frame carries; its
    report is the server's "byovla" map (``ProbeReport.to_dict`` and the edited names)."""
    wrapper = None

    def act(t: int, robot):
        nonlocal wrapper
        frame = robot.frame()
        key = step_key(seed, t)
        if spec is None:
            if t == 0:
                policy.reset()
            image = np.asarray(frame)[None]
            out = np.asarray(policy.sample_actions(key, image, robot.instruction, 1))
            return out[0, 0], None
        if t == 0:
            wrapper = spec.wrap(policy, robot.localizer())
        actions, _, report = wrapper.act(key, frame, robot.instruction, 1)
        return actions[0], {**report.to_dict(), "edited": report.edited_names}  # as the server

    return act


def connect(host: str, port: int, api_key: str | None, timeout: float):
    """openpi's client, retrying for ``timeout`` s while the server is not up yet (the
    0.1.2 client fails at once when nothing listens)."""
    from openpi_client import websocket_client_policy

    deadline = time.monotonic() + timeout
    while True:
        try:
            return websocket_client_policy.WebsocketClientPolicy(host, port, api_key=api_key)
        except (ConnectionRefusedError, OSError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def open_client(host: str, port: int, api_key: str | None, timeout: float, retry_s: float):
    """A robot client's start: (openpi client, the server's metadata, its ``Retry``), with
    the key from ``$BYOVLA_SERVER_API_KEY`` when none is given and one line naming the
    server's policy and BYOVLA settings.

    Raises:
      ValueError: a bad ``retry_s``, named.
    """
    try:
        retry = retrying.Retry(total_s=retry_s)
    except ValueError as e:
        raise ValueError(f"--retry_s: {e}") from None
    client = connect(host, port, api_key or os.environ.get("BYOVLA_SERVER_API_KEY"), timeout)
    meta = client.get_server_metadata()
    print(f"server: {meta['policy']}; BYOVLA: {meta['byovla']}", flush=True)
    return client, meta, retry


def announced(actor, say):
    """``actor`` that says one line per answered call (its chunk, the step it starts at and
    what BYOVLA edited)."""

    def act(t: int, robot):
        actions, report = actor(t, robot)
        edited = f"; BYOVLA edited {report['edited']}" if report and report.get("edited") else ""
        say(f"call {t}: {len(actions)} actions from step {robot.steps}{edited}")
        return actions, report

    return act


def client_episode(client, robot, seed: int, retry: retrying.Retry) -> EpisodeResult:
    """A robot client's episode through ``client``, one line per call; a policy unavailable
    past the retry budget, or any other error, stops the client with one line
    (``SystemExit``)."""
    say = functools.partial(print, flush=True)
    actor = announced(remote_actor(client, seed, retry, say=say), say)
    try:
        return run_episode(robot, actor)
    except PolicyUnavailable as e:
        raise SystemExit(f"robot client: giving up at step {robot.steps}: {e}") from None
    except RuntimeError as e:  # openpi's client: the server's error text
        raise SystemExit(
            f"robot client: the server refused the call at step {robot.steps}: "
            f"{retrying.one_line(e)}"
        ) from None
    except Exception as e:  # noqa: BLE001 - a closed connection, a bad reply: say it, stop
        raise SystemExit(
            f"robot client: stopped at step {robot.steps}: {type(e).__name__}: "
            f"{retrying.one_line(e)}"
        ) from None


def same_actions(local: EpisodeResult, remote: EpisodeResult) -> bool:
    """Whether two episodes took exactly the same actions, call for call."""
    return local.actions.shape == remote.actions.shape and np.array_equal(
        local.actions, remote.actions
    )


def same_edits(local: EpisodeResult, remote: EpisodeResult) -> bool:
    """Whether BYOVLA edited the same regions at every call of the two episodes."""

    def edits(result: EpisodeResult) -> list:
        return [list(r.get("edited", [])) if r else None for r in result.reports]

    return edits(local) == edits(remote)


def compare_in_process(meta: dict, policy_name: str, make_robot, remote: EpisodeResult, seed: int):
    """Runs ``remote``'s episode again in this process (the server's policy from its
    metadata, BYOVLA with the settings it reports, the robot's oracle here) on a fresh
    ``make_robot()``, prints the outcome, and stops the client (``SystemExit``) if any
    action or edit differs from the one over the network."""
    from byovla_jax.factory import create_policy
    from byovla_jax.serving.session import spec_from_metadata

    if meta["policy"]["name"] != policy_name:
        raise ValueError(
            f"comparing in process needs a server of --policy={policy_name}, this one serves "
            f"{meta['policy']['name']!r}"
        )
    policy = create_policy(policy_name, meta["policy"].get("checkpoint", "")).policy
    spec = spec_from_metadata(meta["byovla"])
    local = run_episode(make_robot(), in_process_actor(spec, policy, seed))
    same = same_actions(local, remote)
    edits = same_edits(local, remote)
    print(
        f"in-process: {local.outcome()}; identical actions: {same}; identical edits: {edits}",
        flush=True,
    )
    if not (same and edits):
        raise SystemExit("the in-process episode differs from the one over the network")
    return local


def client_main(
    make_robot, policy_name: str, *, seed: int, control_hz: float, compare: bool, **connection
) -> EpisodeResult:
    """A robot client's run: connect (``open_client``'s ``host``, ``port``, ``api_key``,
    ``timeout``, ``retry_s``), one episode of ``make_robot(control_hz)`` through the server
    with a line per call and one with the time and the edited regions, then with ``compare``
    the same episode in process on a fresh robot (the first one closed, if it can be, to
    free its environment), and the outcome line.

    Raises:
      ValueError: a bad setting, named by its flag (the scripts make it a usage error).
    """
    client, meta, retry = open_client(**connection)
    robot = make_robot(control_hz)
    t0 = time.perf_counter()
    remote = client_episode(client, robot, seed, retry)
    seconds = time.perf_counter() - t0
    print(
        f"{len(remote.actions)} policy calls in {seconds:.2f} s; BYOVLA edited: {remote.edited()}"
    )
    if compare:
        if hasattr(robot, "close"):
            robot.close()
        try:
            compare_in_process(meta, policy_name, make_robot, remote, seed)
        except ValueError as e:
            raise ValueError(f"--compare_in_process: {e}") from None
    print(remote.outcome())
    return remote


def define_client_flags() -> types.SimpleNamespace:
    """The absl flags every robot client script shares (call once, at the script's import):
    ``host``, ``port``, ``api_key``, ``connect_timeout``, ``retry_s``, ``control_hz``,
    ``platform`` and ``compare_in_process``, as flag holders."""
    from absl import flags

    return types.SimpleNamespace(
        host=flags.DEFINE_string("host", "127.0.0.1", "policy server host"),
        port=flags.DEFINE_integer("port", 8000, "policy server port"),
        api_key=flags.DEFINE_string("api_key", None, "API key (default: $BYOVLA_SERVER_API_KEY)"),
        connect_timeout=flags.DEFINE_float(
            "connect_timeout", 60.0, "seconds to wait for the server"
        ),
        retry_s=flags.DEFINE_float(
            "retry_s",
            120.0,
            "seconds to keep resending a step while the policy is unavailable (0: none)",
        ),
        control_hz=flags.DEFINE_float(
            "control_hz",
            0.0,
            "execute actions at this rate, as a real robot (0: as fast as possible)",
        ),
        platform=flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)"),
        compare=flags.DEFINE_bool(
            "compare_in_process", False, "also run the episode in this process and compare actions"
        ),
    )


def run_client_flags(make_robot, policy_name: str, client_flags, seed: int) -> EpisodeResult:
    """``client_main`` with the settings of ``define_client_flags``' holders."""
    f = client_flags
    return client_main(
        make_robot,
        policy_name,
        seed=seed,
        control_hz=f.control_hz.value,
        compare=f.compare.value,
        host=f.host.value,
        port=f.port.value,
        api_key=f.api_key.value,
        timeout=f.connect_timeout.value,
        retry_s=f.retry_s.value,
    )
