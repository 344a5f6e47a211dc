"""The group probe (``ProbeConfig(group=True)``): a cumulative effect no single region shows."""

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.localize.base import FixedLocalizer
from byovla_jax.policies.base import JaxPolicy, PureSampler
from byovla_jax.probe import (
    ProbeConfig,
    group_regions,
    perturb_regions,
    prepare_masks,
    probe_keys,
    run_probe,
)
from byovla_jax.runs.components import settings_config
from byovla_jax.selectors import probe_selector
from byovla_jax.serving import wire
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy
from byovla_jax.step import act_batch
from byovla_jax.types import Region

H = W = 32
BOXES = ((4, 12, 4, 12), (4, 12, 20, 28))  # two object regions


class SumOfTwoPolicy(JaxPolicy):
    """x reacts only when the boxes' summed texture falls below ``threshold``: blurring
    one box alone does not get there, blurring both does (or, with three boxes and a
    threshold between one and two blurred, any two)."""

    def __init__(self, threshold: float, gain: float = 0.1, boxes=BOXES):
        self.threshold, self.gain, self.boxes = threshold, gain, boxes

    def pure_sampler(self, instruction, num_samples):
        def fn(params, key, images):
            x = images.astype(jnp.float32) / 255.0
            t = sum(jnp.std(x[:, r0:r1, c0:c1], axis=(1, 2, 3)) for r0, r1, c0, c1 in self.boxes)
            move = params["gain"] * jax.nn.relu(params["threshold"] - t)  # [B]
            a = jnp.zeros((images.shape[0], num_samples, 4, 7)).at[..., 0].set(move[:, None, None])
            return a

        return PureSampler(fn, {"gain": self.gain, "threshold": self.threshold}, num_samples)


def _scene(boxes=BOXES):
    image = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    regions = []
    for i, (r0, r1, c0, c1) in enumerate(boxes):
        m = np.zeros((H, W), bool)
        m[r0:r1, c0:c1] = True
        regions.append(Region(f"thing{i}", "object", m))
    wall = np.zeros((H, W), bool)
    wall[20:] = True
    return image, regions + [Region("wall", "background", wall)]


def _texture(images, boxes=BOXES):
    x = np.asarray(images, np.float32) / 255.0
    return sum(x[:, r0:r1, c0:c1].std(axis=(1, 2, 3)) for r0, r1, c0, c1 in boxes)


def test_the_group_row_sees_what_no_member_does():
    image, regions = _scene()
    # The threshold lies between "one box blurred" and "both blurred", measured on the
    # probe's own perturbed rows.
    config = ProbeConfig(num_samples=1, group=True)
    key = jax.random.key(0)
    objects = regions[:2]
    rows = [*objects, *group_regions(objects)]
    img, masks, is_object = prepare_masks(image, rows, config)
    t = _texture(perturb_regions(probe_keys(key)[0], img, masks, is_object, config))
    one, both = max(t[1], t[2]), t[3]
    assert both < one < t[0]
    policy = SumOfTwoPolicy(threshold=float((one + both) / 2))

    result = run_probe(policy, key, image, regions, "x", config)
    assert result.deltas.shape == (3,) and np.all(result.deltas[:2] < 1e-9)  # no member
    assert result.group_deltas["object"] > 1e-3  # the group does
    assert "background" not in result.group_deltas  # one background: no group row
    plain = run_probe(policy, key, image, regions, "x", ProbeConfig(num_samples=1))
    np.testing.assert_allclose(result.deltas, plain.deltas, atol=1e-6)
    assert plain.group_deltas == {}


# ----------------------------------------------------------------------------- the group rule

THREE = ((2, 10, 2, 10), (2, 10, 12, 20), (2, 10, 22, 30))
RULE = ByovlaConfig(tau_object=1e-3, probe=ProbeConfig(num_samples=1, group=True))


def _any_two_policy():
    """A policy over three boxes that reacts when two or more of them are blurred: the
    threshold lies between the most texture with two blurred and the least with one."""
    image, regions = _scene(THREE)
    objects = regions[:3]
    img, masks, is_object = prepare_masks(image, [*objects, *group_regions(objects)], RULE.probe)
    rows = perturb_regions(probe_keys(jax.random.key(0))[0], img, masks, is_object, RULE.probe)
    x = np.asarray(rows, np.float32) / 255.0
    std = np.array([[x[n, r0:r1, c0:c1].std() for r0, r1, c0, c1 in THREE] for n in (0, 4)])
    original, blurred = std  # per box: as it is, blurred (the group row blurs all three)
    total = original.sum()
    one = max(total - original[i] + blurred[i] for i in range(3))  # the most texture left
    two = max(total - original[i] - original[j] + blurred[i] + blurred[j]
              for i in range(3) for j in range(i + 1, 3))  # fmt: skip
    assert two < min(total - original[i] + blurred[i] for i in range(3)) <= one
    low_one = min(total - original[i] + blurred[i] for i in range(3))
    return SumOfTwoPolicy(float((two + low_one) / 2), boxes=THREE), image, regions


def test_the_rule_edits_members_by_delta_until_the_rest_is_below_tau():
    """No member alone reaches tau, the three together do, the two after the top one too:
    the rule edits two of the three (the rest after them, one box, is below tau), at the
    cost of one extra call; without the group probe nothing is edited."""
    policy, image, regions = _any_two_policy()
    key = jax.random.key(0)
    chosen = probe_selector(key, policy, image, regions, "x", RULE)
    objects = [c for c in chosen if c.kind == "object"]
    assert all(c.delta < RULE.tau_object for c in objects)
    assert sum(c.sensitive for c in objects) == 2
    assert all("member" in c.why and "group of 3 objects" in c.why for c in objects if c.sensitive)
    assert all(c.extra["extra_probe_calls"] == 1 and c.extra["group_delta"] > 1e-3
               for c in objects)  # fmt: skip
    plain = probe_selector(key, policy, image, regions, "x", ByovlaConfig(
        tau_object=1e-3, probe=ProbeConfig(num_samples=1)))  # fmt: skip
    assert not any(c.sensitive for c in plain)
    assert all("extra_probe_calls" not in c.extra for c in plain)


def test_the_wrapper_reports_the_extra_call_and_edits_the_chosen_members():
    policy, image, regions = _any_two_policy()
    wrapper = Byovla(policy, FixedLocalizer(regions), RULE)
    _, report = wrapper.edit(jax.random.key(0), image, "x")
    assert report.extra_probe_calls == 1 and report.fallback is None
    assert len([n for n in report.edited_names if n.startswith("thing")]) == 2


def test_the_batched_step_runs_the_rule_as_each_episode_alone():
    """Two episodes, one where the rule fires (textured boxes) and one where it does not (a
    flat frame): the batched step's decisions and actions are each episode's own."""
    policy, image, regions = _any_two_policy()
    frames = [image, np.full_like(image, 128)]
    keys = [jax.random.key(1), jax.random.key(2)]
    together = [Byovla(policy, FixedLocalizer(regions), RULE) for _ in frames]
    alone = [Byovla(policy, FixedLocalizer(regions), RULE) for _ in frames]
    out = act_batch(together, keys, frames, ["x", "x"], 1)
    for (a, e, rep), w, k, f in zip(out, alone, keys, frames, strict=True):
        a1, e1, rep1 = w.act(k, f, "x", 1)
        np.testing.assert_allclose(a, a1, atol=1e-5)
        np.testing.assert_array_equal(e, e1)
        assert [(r.name, r.sensitive) for r in rep.regions] == [
            (r.name, r.sensitive) for r in rep1.regions]  # fmt: skip
        assert rep.extra_probe_calls == rep1.extra_probe_calls
    assert [rep.extra_probe_calls for _, _, rep in out] == [1, 0]


def test_the_server_takes_both_probe_options_from_its_config():
    """``--config.byovla.probe.group`` / ``.background_perturbation``, as serve_policy.py
    reads them: the served BYOVLA runs the group rule and announces the options."""
    policy, image, regions = _any_two_policy()
    c = settings_config(RULE)
    c.probe.background_perturbation = "recolour"
    served = ServedPolicy(policy, "analytic", byovla=ByovlaSpec(c))
    probe = served.metadata()["byovla"]["config"]["probe"]
    assert probe["group"] is True and probe["background_perturbation"] == "recolour"
    reply = served.new_session().step(wire.Observation(image, "x", regions, True, 0))
    assert len([n for n in reply["byovla"]["edited"] if n.startswith("thing")]) == 2
