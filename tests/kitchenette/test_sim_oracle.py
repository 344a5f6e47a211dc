"""The simulator-oracle localizer: true regions, their masks, realistic degradation."""

import jax
import numpy as np
import pytest

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render, truth
from byovla_jax.kitchenette.oracle import LOCALIZERS, OracleConfig, OracleLocalizer, oracle_regions
from byovla_jax.types import annotate

SIZE = 40


@pytest.fixture(scope="module")
def state():
    return jax.jit(env.reset)(
        jax.random.key(0),
        env.make_scene(
            1, ["orange", "green knife", "silver lid", "olive oil", "pink plate"], wall_variant=1
        ),
    )


def test_oracle_names_everything_but_the_task_pair(state):
    regions = oracle_regions(state, SIZE)
    names = {r.name: r.kind for r in regions}
    assert "eggplant" not in names and "pot" not in names and "robot gripper" not in names
    for n in ["orange", "green knife", "silver lid", "olive oil", "pink plate"]:
        assert names[n] == "object"
    for n in ["yellow tiles", "wooden counter", "sink", "stove"]:
        assert names[n] == "background"
    lab = np.asarray(render.labels(state, SIZE))
    for r in regions:
        label = render.label_names(state.scene).index(r.name)
        np.testing.assert_array_equal(r.mask, lab == label)


def test_localizer_reads_the_state_the_frame_carries(state):
    loc = LOCALIZERS.create("oracle")  # the registered part: built by the frame's oracle
    assert loc.needs_frame_info
    frame = truth.frame(state, SIZE)
    regions = loc.localize(frame, cat.INSTRUCTIONS[1])
    assert isinstance(loc._part, OracleLocalizer) and loc._part.config == OracleConfig()
    assert [r.name for r in regions] == [r.name for r in oracle_regions(state, SIZE)]
    assert len(regions) == 9
    # Without its label map the oracle renders the labels itself: the same masks.
    bare = annotate(np.asarray(frame), state=jax.device_get(state))
    for a, b in zip(loc.localize(bare, "x"), regions, strict=True):
        np.testing.assert_array_equal(a.mask, b.mask)
    with pytest.raises(ValueError, match="carries none"):
        loc.localize(np.asarray(frame), cat.INSTRUCTIONS[1])
    with pytest.raises(ValueError, match="labels are"):
        loc.localize(annotate(frame, labels=np.zeros((SIZE, SIZE + 1), int)), "x")
    batch = jax.tree.map(lambda x: np.stack([x, x]), jax.device_get(state))
    with pytest.raises(ValueError, match="unbatched"):
        loc.localize(annotate(frame, state=batch), "x")


def test_oracle_is_built_from_keyword_options(state):
    loc = LOCALIZERS.create("oracle", miss_prob=1.0, relevant_surfaces=["counter"], seed=3)
    assert loc.localize(truth.frame(state, SIZE), "x") == []
    assert loc._part.config == OracleConfig(miss_prob=1.0, relevant_surfaces=("counter",), seed=3)
    with pytest.raises(ValueError, match="unknown oracle option.*size"):
        OracleLocalizer(size=SIZE)
    with pytest.raises(ValueError, match="not both"):
        OracleLocalizer(OracleConfig(), miss_prob=0.5)
    with pytest.raises(ValueError, match="miss_prob"):
        OracleLocalizer(miss_prob=2.0)


def test_degradation_dilate_erode_miss(state):
    exact = {r.name: r.mask for r in oracle_regions(state, SIZE)}
    grown = {
        r.name: r.mask
        for r in oracle_regions(state, SIZE, config=OracleConfig(dilate_px=2, seed=1))
    }
    shrunk = {
        r.name: r.mask for r in oracle_regions(state, SIZE, config=OracleConfig(erode_px=1, seed=1))
    }
    sizes = [(exact[n].sum(), grown[n].sum()) for n in ["orange", "silver lid", "pink plate"]]
    assert all(g >= e for e, g in sizes) and any(g > e for e, g in sizes)
    for n in grown:
        assert not (exact[n] & ~grown[n]).any()  # dilation is a superset
    for n in shrunk:
        assert not (shrunk[n] & ~exact[n]).any()  # erosion is a subset
    # Backgrounds keep their exact masks.
    np.testing.assert_array_equal(grown["sink"], exact["sink"])
    # Missed regions: with miss_prob=1 the episode names nothing.
    loc = OracleLocalizer(OracleConfig(miss_prob=1.0))
    assert loc.localize(truth.frame(state, SIZE), "x") == []

    # Partial misses are decided once per episode and repeat with the seed.
    def episode_names(seed):
        loc = OracleLocalizer(OracleConfig(miss_prob=0.5, seed=seed))
        frame = truth.frame(state, SIZE)
        first, second = loc.localize(frame, "x"), loc.localize(frame, "x")
        return [r.name for r in first], [r.name for r in second]

    a1, a2 = episode_names(3)
    assert a1 == a2 and (a1, a2) == episode_names(3)
    assert 0 < len(a1) < 9


def test_bad_config():
    with pytest.raises(ValueError, match="miss_prob"):
        OracleConfig(miss_prob=1.5)
    with pytest.raises(ValueError, match="dilate_px"):
        OracleConfig(dilate_px=-1)


def test_relevant_surfaces_are_never_listed(state):
    cfg = OracleConfig(relevant_surfaces=("counter",))
    names = {r.name for r in oracle_regions(state, SIZE, config=cfg)}
    assert "wooden counter" not in names
    assert {"yellow tiles", "sink", "stove", "orange"} <= names
    loc = OracleLocalizer(cfg)
    assert "wooden counter" not in {r.name for r in loc.localize(truth.frame(state, SIZE), "x")}
    with pytest.raises(ValueError, match="relevant_surfaces"):
        OracleConfig(relevant_surfaces=("table",))
    with pytest.raises(ValueError, match="relevant_surfaces"):
        OracleConfig(relevant_surfaces="counter")
