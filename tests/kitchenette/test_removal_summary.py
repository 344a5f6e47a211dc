"""The removal analysis' later-frame schedule and its summary of sets and later frames."""

import pytest

from byovla_jax.benchmark import removal
from byovla_jax.benchmark.removal_summary import format_summary, summarize

TAU = 0.002


def _row(region, kind, probe, rem, frame="first", **extra):
    return {"trial": 0, "condition": "objects", "region": region, "kind": kind, "tau": TAU,
            "probe_delta": probe, "removal_delta": rem, "probe_selected": probe >= TAU,
            "removal_matters": rem >= TAU, "gradcam_selected": False, "frame": frame,
            **extra}  # fmt: skip


def _set(rem, members_rem, frame, probe=0.001, member_probe=False, **extra):
    return _row("all objects", "object_set", probe, rem, frame,
                members=["a", "b"], member_probe_selected=member_probe,
                member_gradcam_selected=False, member_matters=max(members_rem) >= TAU,
                max_member_removal_delta=max(members_rem), **extra)  # fmt: skip


def test_later_calls_are_every_nth_call_capped():
    assert removal.later_calls(15) == [4, 8, 12]
    assert removal.later_calls(15, 4, 2) == [4, 8] and removal.later_calls(2, 4, 3) == []
    assert removal.later_calls(2, 1, 1) == [1] and removal.later_calls(15, 4, 0) == []
    with pytest.raises(ValueError, match="every >= 1"):
        removal.later_calls(15, 0, 3)


def test_summary_counts_sets_that_matter_when_no_member_does_and_scores_later_frames():
    rows = [
        _row("a", "object", 0.003, 0.001),
        _row("b", "object", 0.0001, 0.0005),
        _set(0.004, [0.001, 0.0005], "first"),  # matters, no member does
        _row("a", "object", 0.003, 0.003, "later"),
        _row("wall", "background", 0.0001, 0.002, "later"),
        _set(0.005, [0.003, 0.0001], "later", member_probe=True),  # a member matters
        _set(0.0001, [0.0001, 0.0001], "later", probe=0.003),
    ]
    s = summarize(rows)
    assert s["all"]["n"] == 2 and s["object"]["matters"] == 0  # first frames, single regions
    later = s["later_frames"]
    assert later["all"]["n"] == 2 and later["all"]["matters"] == 2
    assert later["all"]["probe"]["recall"] == 0.5 and later["all"]["probe"]["precision"] == 1.0
    sets = s["object_sets"]
    assert (sets["first"]["n"], sets["first"]["matters"]) == (1, 1)
    assert sets["first"]["matters_without_member"] == 1
    assert sets["later"]["matters_without_member"] == 0 and sets["later"]["matters"] == 1
    assert sets["all"]["n"] == 3 and sets["all"]["matters_without_member"] == 1
    assert sets["later"]["probe_any_member"]["recall"] == 1.0
    assert sets["later"]["probe"]["precision"] == 0.0  # the union probe chose the wrong set
    text = format_summary(s)
    assert "Later frames" in text and "removed together" in text
    assert "| first | 1 | 1 | 1 | probe on the union |" in text
    # A summary of first-frame rows alone (earlier runs) has neither part.
    plain = format_summary(summarize(rows[:2]))
    assert "Later frames" not in plain and "removed together" not in plain
    assert "plus" not in s["all"] and "BYOVLA+" not in text  # rows from before v3 part 2


def test_summary_scores_byovla_plus_where_the_rows_have_it():
    rows = [
        _row("a", "object", 0.001, 0.003, plus_delta=0.001, plus_selected=True),  # group rule
        _row("b", "object", 0.001, 0.0001, plus_delta=0.001, plus_selected=False),
        _set(
            0.004,
            [0.003, 0.0001],
            "first",
            plus_delta=0.005,
            plus_selected=True,
            member_plus_selected=True,
        ),  # fmt: skip
    ]
    s = summarize(rows)
    assert s["object"]["plus"]["recall"] == 1.0 and s["object"]["probe"]["recall"] == 0.0
    assert s["object_sets"]["first"]["plus"]["recall"] == 1.0
    assert s["object_sets"]["first"]["plus_any_member"]["precision"] == 1.0
    text = format_summary(s)
    assert "| BYOVLA+ probe |" in text and "BYOVLA+ group row" in text
