"""The methods x conditions heatmap of the committed v3 results, and its chosen few."""

import json
import pathlib

from byovla_jax.benchmark.heatmap import chosen_few, plot_heatmap

RESULTS = pathlib.Path(__file__).resolve().parents[2] / "experiments/results/kitchenette"


def _cell(method, condition, rate):
    return {
        "method": method,
        "condition": condition,
        "rate": rate,
        "ci_low": rate - 0.1,
        "ci_high": min(1.0, rate + 0.1),
        "trials": 100,
    }


def test_the_chosen_few_are_the_anchors_the_best_row_and_the_full_oracle():
    conditions = ("nominal", "objects")
    rates = {
        "vla": (0.99, 0.6),
        "byovla": (0.9, 0.7),
        "a": (0.5, 0.8),
        "b": (0.99, 0.75),
        "byovla_oracle_edit": (0.99, 0.9),
        "byovla_nosens_oracle_edit": (0.99, 0.99),
    }
    cells = [_cell(m, c, r) for m, rs in rates.items() for c, r in zip(conditions, rs, strict=True)]
    few = chosen_few(cells, list(rates), conditions)
    # "a" is best where it counts (objects), whatever its nominal rate; the oracle rows
    # compete for nothing
    assert few == ["vla", "byovla", "a", "byovla_nosens_oracle_edit"]


def test_the_committed_results_draw_one_readable_figure(tmp_path):
    results = json.loads((RESULTS / "results.json").read_text())
    path = tmp_path / "heatmap.png"
    plot_heatmap(results["results"], results["methods"], results["conditions"], path)
    from PIL import Image

    width, height = Image.open(path).size
    assert len(results["methods"]) >= 13 and width < 2000 and height < 1200
    assert (RESULTS / "success_heatmap.png").is_file()  # replot wrote it beside the bars
