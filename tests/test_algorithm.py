"""The step core (``algorithm``) over explicit episode states, and the parts' contracts."""

import dataclasses

import jax
import numpy as np
import pytest

from byovla_jax import algorithm
from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors.base import BackgroundEditor, FunctionBackgroundEditor
from byovla_jax.episode import EpisodeState, make_parts
from byovla_jax.localize.base import FixedLocalizer
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.selection import Selector
from byovla_jax.types import Region, RegionResult

POLICY = BoxStatisticPolicy("top_left", noise_std=0.05)
CONFIG = ByovlaConfig(
    tau_object=0.002,
    tau_background=0.0,  # every background is searched
    probe_every=2,  # a probe, a reuse, a probe
    probe=ProbeConfig(num_samples=2),
    object_editor={"name": "opencv_telea", "options": {"dilation": 1}},
    background_editor={"name": "neutral_search", "options": {"max_rounds": 1}},
)


def _box(r0, r1, c0, c1, shape=(24, 24)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m


def _scene(seed: int):
    frame = np.random.default_rng(seed).integers(0, 256, (24, 24, 3), dtype=np.uint8)
    regions = [
        Region("cup", "object", _box(2, 8, 2, 8)),
        Region("wall", "background", _box(12, 20, 0, 24)),
    ]
    return frame, regions


def _same_report(a, b):
    assert (a.step, a.probed, a.fallback, a.notes) == (b.step, b.probed, b.fallback, b.notes)
    for x, y in zip(a.regions, b.regions, strict=True):
        assert (x.name, x.sensitive, x.edited, x.why) == (y.name, y.sensitive, y.edited, y.why)


def test_the_states_given_are_not_changed():
    frame, regions = _scene(0)
    parts = make_parts(POLICY, FixedLocalizer(regions), CONFIG)
    start = EpisodeState()
    keys = [jax.random.key(0)]
    after_probe, _ = algorithm.edit([parts], [start], keys, [frame], ["x"])
    assert start.step == 0 and not start.decisions and start.probed_at is None
    assert start.report is None
    decisions = dict(after_probe[0].decisions)
    colours = {k: d.colour for k, d in decisions.items()}
    # a reuse frame (its background re-painted), then a new probe, from the same state
    for _ in range(2):
        nxt, out = algorithm.edit([parts], after_probe, keys, [frame], ["x"])
        assert not out[0][1].probed and nxt[0].step == 2
    assert dict(after_probe[0].decisions) == decisions and after_probe[0].step == 1
    assert {k: d.colour for k, d in after_probe[0].decisions.items()} == colours
    with pytest.raises(TypeError):  # read-only
        after_probe[0].decisions[("cup", "object")] = None
    with pytest.raises(dataclasses.FrozenInstanceError):
        after_probe[0].step = 5


def test_a_facade_episode_equals_the_core_on_the_same_parts_states_and_keys():
    frame, regions = _scene(1)
    byovla = Byovla(POLICY, FixedLocalizer(regions), CONFIG)
    parts = make_parts(POLICY, FixedLocalizer(regions), CONFIG)
    state = EpisodeState()
    for t in range(3):
        key = jax.random.key(10 + t)
        image = np.roll(frame, t, axis=1)
        a1, e1, r1 = byovla.act(key, image, "x", 2)
        (state,), [(a2, e2, r2)] = algorithm.act([parts], [state], [key], [image], ["x"], 2)
        np.testing.assert_array_equal(e1, e2)
        np.testing.assert_array_equal(a1, a2)
        _same_report(r1, r2)
        assert byovla.step == state.step == t + 1 and byovla.state.probed_at == state.probed_at
    assert [k for k in byovla.state.decisions] == [k for k in state.decisions]


class _KeyPainter(BackgroundEditor):
    """Only ``__call__``: paints the mask a colour drawn from the key."""

    def __init__(self):
        self.calls = 0

    def __call__(self, key, policy, image, mask, instruction, *, tau, probe):
        self.calls += 1
        colour = np.asarray(jax.random.randint(key, (3,), 0, 256), np.uint8).tolist()
        out = np.array(image)
        out[mask] = colour
        return out, {"outcome": "passed", "edited": True, "colour": colour, "why": "painted"}


def test_a_background_editor_with_only_call_works_through_the_defaults():
    frame, regions = _scene(2)
    editor = _KeyPainter()
    keys = [jax.random.key(3), jax.random.key(4)]
    masks = [r.mask for r in regions]
    batch = editor.search_batch(keys, POLICY, [frame, frame], masks, "x", [0.0, 0.0], None)
    for k, m, (image, info) in zip(keys, masks, batch, strict=True):
        want, want_info = editor(k, POLICY, frame, m, "x", tau=0.0, probe=None)
        np.testing.assert_array_equal(image, want)
        assert info == want_info
    assert editor.batch_key() is None and editor.needs_frame_info is False

    # two episodes in one step: each search alone; between probes the default fill
    config = dataclasses.replace(CONFIG, probe_every=None, tau_object=1.0)
    ws = [Byovla(POLICY, FixedLocalizer(regions), config, background_editor=_KeyPainter())]
    ws.append(Byovla(POLICY, FixedLocalizer(regions), config, background_editor=_KeyPainter()))
    for t in range(2):
        out = [w.edit(jax.random.key(t), frame, "x") for w in ws]
        for w, (edited, report) in zip(ws, out, strict=True):
            wall = {r.name: r for r in report.regions}["wall"]
            colour = w.state.decisions[("wall", "background")].colour
            assert wall.edited and (edited[regions[1].mask] == colour).all()
            assert report.probed == (t == 0) and w.background_editor.calls == 1


def test_a_plain_function_is_refused_as_a_background_editor_unless_wrapped():
    def paint(key, policy, image, mask, instruction, *, tau, probe):
        out = np.array(image)
        out[mask] = 7
        return out, {"colour": [7, 7, 7], "why": "seven"}

    frame, regions = _scene(3)
    with pytest.raises(ValueError, match="must be an editors.base.BackgroundEditor"):
        make_parts(POLICY, FixedLocalizer(regions), CONFIG, background_editor=paint)
    wrapped = FunctionBackgroundEditor(paint)
    config = dataclasses.replace(CONFIG, tau_object=1.0)
    edited, report = Byovla(
        POLICY, FixedLocalizer(regions), config, background_editor=wrapped
    ).edit(jax.random.key(0), frame, "x")
    assert (edited[regions[1].mask] == 7).all() and report.edited_names == ["wall"]


class _CountingSelector(Selector):
    """Edits every background; frames with the same config share one ``select_batch``."""

    def __init__(self):
        self.batches: list[int] = []

    def __call__(self, key, policy, image, regions, instruction, config):
        return [
            RegionResult(r.name, r.kind, None, 0.0, r.kind == "background", False, "bg")
            for r in regions
        ]

    def select_batch(self, keys, policy, images, regions, instructions, config):
        self.batches.append(len(keys))
        return super().select_batch(keys, policy, images, regions, instructions, config)

    def batch_key(self, config):
        return config


def test_the_step_batches_selectors_by_their_declared_key():
    frame, regions = _scene(4)
    selector = _CountingSelector()
    parts = [make_parts(POLICY, FixedLocalizer(regions), CONFIG, selector=selector)] * 3
    states, out = algorithm.edit(
        parts, [EpisodeState()] * 3, [jax.random.key(i) for i in range(3)], [frame] * 3, ["x"] * 3
    )
    assert selector.batches == [3]
    assert all(r.probed and r.edited_names == ["wall"] for _, r in out)
    assert all(s.step == 1 and s.probed_at == 0 for s in states)
