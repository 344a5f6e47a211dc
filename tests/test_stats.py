"""Statistics of the benchmark, against hand-computed values."""

import pytest

from byovla_jax.stats import mcnemar_exact, selection_scores, spearman, wilson_interval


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


def test_spearman_against_hand_computed_values():
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # Ranks x: 1 2 3 4 5, y: 2 1 4 3 5; sum d^2 = 4; rho = 1 - 6*4 / (5*24) = 0.8.
    assert spearman([0.1, 0.2, 0.3, 0.4, 0.5], [2, 1, 4, 3, 5]) == pytest.approx(0.8)
    # Ties get average ranks: y ranks 1.5 1.5 3 -> Pearson with 1 2 3 = 0.866...
    assert spearman([1, 2, 3], [7, 7, 9]) == pytest.approx(3**0.5 / 2)
    assert spearman([1, 2, 3], [5, 5, 5]) is None and spearman([1], [2]) is None
    with pytest.raises(ValueError, match="length"):
        spearman([1, 2], [1])


def test_selection_scores_hand_made():
    s = selection_scores([True, True, False, False, True], [True, False, True, False, True])
    assert (s["tp"], s["fp"], s["fn"], s["tn"]) == (2, 1, 1, 1)
    assert s["precision"] == pytest.approx(2 / 3) and s["recall"] == pytest.approx(2 / 3)
    assert s["agreement"] == pytest.approx(3 / 5)
    none = selection_scores([False, False], [False, True])
    assert none["precision"] is None and none["recall"] == 0.0
