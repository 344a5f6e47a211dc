"""The repository stands alone: its fixtures live in tests/fixtures, the tests read nothing
outside the checkout, and a skip that blames a missing file fails the run."""

from __future__ import annotations

import pathlib
import re

import pytest
from fixture_paths import FIXTURES, REPO, missing_file_skip

pytest_plugins = ("pytester",)

TESTS = pathlib.Path(__file__).resolve().parent


def test_fixture_folder_is_complete_and_small():
    for rel in (
        "octo/tiny_golden.npz",
        "octo/tiny_checkpoint/300000/default/checkpoint",
        "octo/tiny_t5_config/config.json",
        "octo/param_tree_tiny.json",
        "bridge_debug/1.0.0/features.json",
        "bridge_debug/1.0.0/bridge_dataset-train.tfrecord-00000-of-00001",
    ):
        assert (FIXTURES / rel).is_file(), rel
    size = sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file())
    assert size <= 25 * 2**20, f"tests/fixtures is {size / 2**20:.1f} MiB"


def test_nothing_looks_outside_the_repository():
    pattern = re.compile(r"\.\./shared|/work/shared|parent\s*/\s*[\"']shared[\"']|REPO\.parent")
    offenders = [
        str(p.relative_to(REPO))
        for p in list(TESTS.rglob("*.py")) + list((REPO / "experiments").rglob("*.py"))
        if p != pathlib.Path(__file__).resolve() and pattern.search(p.read_text())
    ]
    assert offenders == []


@pytest.mark.parametrize(
    "reason,missing",
    [
        ("fixture not found at tests/fixtures/octo", True),
        ("shared folder not found at /x/shared", True),
        ("the shipped kitchenette checkpoint is absent", True),
        ("needs a GPU/TPU; this machine has only a CPU", False),
        ("could not import 'torch': No module named 'torch'", False),
        ("set OCTO_CHECKPOINT to a released Octo checkpoint folder to run this", False),
    ],
)
def test_missing_file_reasons(reason, missing):
    assert missing_file_skip(reason) is missing


def test_a_skip_for_a_missing_file_fails_the_run(pytester):
    pytester.makeconftest((TESTS / "conftest.py").read_text())
    pytester.makepyfile(
        test_x="""
        import pytest

        def test_missing():
            pytest.skip("fixture not found at tests/fixtures/nothing")

        def test_other_skip():
            pytest.skip("needs a GPU/TPU; this machine has only a CPU")
        """
    )
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1, skipped=1)
    result.stdout.fnmatch_lines(["*skipped for a missing file*"])
