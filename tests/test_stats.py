"""Statistics of the benchmark, against hand-computed values."""

import pytest

from byovla_jax.stats import mcnemar_exact, wilson_interval


def test_mcnemar_hand_made_tables():
    # 6 pairs only a succeeds, 1 only b: p = 2 * (1 + 7) / 2**7 = 0.125.
    a = [1] * 6 + [0] * 1 + [1] * 10 + [0] * 3
    b = [0] * 6 + [1] * 1 + [1] * 10 + [0] * 3
    r = mcnemar_exact(a, b)
    assert (r["a_only"], r["b_only"], r["n_discordant"]) == (6, 1, 7)
    assert r["p_value"] == pytest.approx(0.125)
    # 10 vs 0: p = 2 / 2**10.
    assert mcnemar_exact([1] * 10, [0] * 10)["p_value"] == pytest.approx(2 / 1024)
    # Symmetric in its arguments' roles; balanced tables give p = 1.
    assert mcnemar_exact(b, a)["p_value"] == pytest.approx(0.125)
    assert mcnemar_exact([1, 0, 1, 0], [0, 1, 0, 1])["p_value"] == 1.0
    # No discordant pair: nothing to test.
    assert mcnemar_exact([1, 0], [1, 0]) == {
        "a_only": 0,
        "b_only": 0,
        "n_discordant": 0,
        "p_value": 1.0,
    }


def test_mcnemar_rejects_unpaired_input():
    with pytest.raises(ValueError, match="equal lengths"):
        mcnemar_exact([1, 0], [1])
    with pytest.raises(ValueError, match="no paired"):
        mcnemar_exact([], [])


def test_wilson_zero_and_full():
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0 and hi == pytest.approx(0.037, abs=1e-3)
    lo, hi = wilson_interval(100, 100)
    assert hi == 1.0 and lo == pytest.approx(0.963, abs=1e-3)
