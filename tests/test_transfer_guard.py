"""GPU readiness without a GPU: after warm-up, a BYOVLA step moves only what it must.

The model's parameters live on the device once (``OctoPolicy.pure_sampler``); the frame,
its masks and the small per-call inputs cross explicitly (``jax.device_put``), and the
results come back explicitly (``jax.device_get``). Under ``jax.transfer_guard("disallow")``
any implicit transfer (a numpy array handed to a jitted call, ``np.asarray`` of a device
array, a Python int folded into a key) raises, so these tests fail if one creeps back into
the probe, the colour search, the act or the server's raw batch.
"""

import jax
import numpy as np
import pytest

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors.recolor import NeutralRecolor, RecolorConfig
from byovla_jax.factory import create_policy
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import render, trials, truth
from byovla_jax.kitchenette.oracle import LOCALIZERS, oracle_regions
from byovla_jax.probe import ProbeConfig, run_probe
from byovla_jax.step import act_batch

pytestmark = pytest.mark.slow

PROBE = ProbeConfig(num_samples=2)


@pytest.fixture(scope="module")
def policy():
    return create_policy("kitchenette").policy


def _guarded(fn):
    fn()  # warm-up: compiles, and puts the params on the device
    with jax.transfer_guard("disallow"):
        return fn()


def test_sampler_params_live_on_the_device_once(policy):
    a = policy.pure_sampler(cat.INSTRUCTIONS[0], 2).params
    b = policy.pure_sampler(cat.INSTRUCTIONS[0], 2).params
    leaves = jax.tree.leaves(a)
    assert leaves and all(isinstance(x, jax.Array) for x in leaves)
    assert all(x is y for x, y in zip(leaves, jax.tree.leaves(b), strict=True))  # not re-sent


def test_probe_search_and_act_make_no_implicit_transfer(policy):
    state = trials.trial_state("screening", 0, 0, "background")
    frame = truth.frame(state)
    regions = oracle_regions(jax.device_get(state), 64)
    text, key = cat.INSTRUCTIONS[0], jax.random.key(0)
    deltas = _guarded(lambda: run_probe(policy, key, frame, regions, text, PROBE).deltas)
    assert deltas.shape == (len(regions),) and np.isfinite(deltas).all()
    wall = next(r for r in regions if r.kind == "background")
    for shading in ("flat", "keep"):
        search = NeutralRecolor(RecolorConfig(max_rounds=1, shading=shading))
        _, info = _guarded(lambda s=search: s(key, policy, frame, wall.mask, text, tau=1e-3,
                                              probe=PROBE))  # fmt: skip
        assert info["candidates"] >= 1
    actions = _guarded(lambda: policy.sample_actions(key, np.asarray(frame)[None], text, 1))
    assert np.asarray(actions).shape == (1, 1, 4, 7)


@pytest.mark.parametrize("shading", ["flat", "keep"])
def test_a_batched_byovla_step_makes_no_implicit_transfer(policy, shading):
    """Two episodes with different instructions: probed (every region sensitive at tau 0),
    searched, edited and acted on in one step, then one episode alone."""
    config = ByovlaConfig(
        tau_object=0.0, tau_background=0.0, probe=PROBE, probe_every=1,
        background_editor={"name": "neutral_search",
                           "options": {"max_rounds": 1, "shading": shading}},
    )  # fmt: skip
    states = trials.trial_states("screening", [0, 1], 0, "background")
    images, labels = jax.device_get(jax.vmap(render.render_with_labels)(states))
    frames = truth.frames(states, images, labels)
    texts = [cat.INSTRUCTIONS[0], cat.INSTRUCTIONS[1]]
    ws = [Byovla(policy, LOCALIZERS.create("oracle"), config) for _ in frames]
    keys = [jax.random.key(1), jax.random.key(2)]

    def step():
        out = act_batch(ws, keys, frames, texts, 1)
        return out, ws[0].act(keys[0], frames[0], texts[0], 1)

    out, alone = _guarded(step)
    for _, _, report in out:
        assert report.probed and report.fallback is None
        assert all(r.edited for r in report.regions)
    assert alone[2].probed and alone[2].fallback is None


def test_the_servers_raw_batch_makes_no_implicit_transfer(policy):
    from byovla_jax.serving import wire
    from byovla_jax.serving.batching import step_batch
    from byovla_jax.serving.session import ServedPolicy

    served = ServedPolicy(policy, "kitchenette")
    image = np.asarray(render.render(trials.trial_state("evaluation", 0, 0, "objects")))
    obs = wire.parse_observation({wire.OBS_IMAGE: image, wire.PROMPT: cat.INSTRUCTIONS[0]})
    for n in (1, 2):  # one robot alone, and two in one call
        sessions = [served.new_session() for _ in range(n)]
        replies = _guarded(lambda s=sessions: step_batch(s, [obs] * len(s)))
        for reply in replies:
            assert isinstance(reply, dict), reply  # a disallowed transfer is the request's error
            assert reply["actions"].shape == (4, 7) and np.isfinite(reply["actions"]).all()
