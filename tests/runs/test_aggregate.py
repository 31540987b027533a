"""Across-seed aggregation: means and Student-t intervals against hand computations."""

from __future__ import annotations

import csv
import io
import math

import pytest

from covermarl.runs.aggregate import (
    aggregate_records,
    format_stat,
    seed_metrics,
    stat_of,
    to_csv,
    to_markdown,
)

# Two-sided 95% Student-t quantiles t_{0.975, df} from the standard table.
T975 = {1: 12.7062047, 3: 3.1824463}


def _rec(config: str, seed: int, coverage: float | None, status: str = "done") -> dict:
    result = None
    if status != "failed":
        result = {
            "summary": {
                "coverage_pct": {"mean": coverage, "ci95": [None, None]},
                "steps_to_100": {"mean": None, "ci95": [None, None]},  # censored everywhere
            },
            "wall_s": 2.0 * seed,
        }
    return {"config": config, "seed": seed, "status": status, "result": result}


def test_stat_matches_hand_computation() -> None:
    # values 1, 2, 3, 4: mean 2.5, s^2 = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3
    st = stat_of([1.0, 2.0, 3.0, 4.0])
    half = T975[3] * math.sqrt(5.0 / 3.0) / 2.0
    assert st.n == 4
    assert st.mean == pytest.approx(2.5)
    assert st.low == pytest.approx(2.5 - half, rel=1e-6)
    assert st.high == pytest.approx(2.5 + half, rel=1e-6)
    assert st.half_width == pytest.approx(half, rel=1e-6)


def test_one_seed_has_no_interval() -> None:
    st = stat_of([7.0])
    assert st.mean == 7.0 and math.isnan(st.low) and math.isnan(st.high)
    assert st.to_json() == {"mean": 7.0, "ci95": [None, None], "n": 1}
    assert format_stat(st) == "7.00"


def test_seed_metrics_reads_summary_means_and_scalars() -> None:
    res = {
        "summary": {"coverage_pct": {"mean": 60.0}, "steps_to_95": {"mean": None}},
        "wall_s": 3.5,
        "run_dir": "x",
        "flag": True,
    }
    assert seed_metrics(res) == {"coverage_pct": 60.0, "wall_s": 3.5}


def test_aggregate_rows_against_hand_computation() -> None:
    records = [
        _rec("a", 0, 50.0),
        _rec("a", 1, 52.0),
        _rec("b", 0, 80.0),
        _rec("b", 1, 0.0, status="failed"),
    ]
    rows = aggregate_records(records)
    assert [r.config for r in rows] == ["a", "b"]
    a, b = rows
    # a: mean 51, s = sqrt(2), half = t_{.975,1} * sqrt(2) / sqrt(2) = 12.706
    assert a.n_seeds == 2 and a.n_failed == 0
    assert a.stats["coverage_pct"].mean == pytest.approx(51.0)
    assert a.stats["coverage_pct"].half_width == pytest.approx(T975[1], rel=1e-6)
    assert a.stats["wall_s"].mean == pytest.approx(1.0)  # seeds 0, 1 -> 0 s and 2 s
    assert "steps_to_100" not in a.stats  # null on every seed
    assert b.n_seeds == 1 and b.n_failed == 1
    assert b.stats["coverage_pct"].mean == 80.0 and b.stats["coverage_pct"].n == 1


def test_markdown_and_csv_carry_the_numbers() -> None:
    rows = aggregate_records([_rec("a", 0, 50.0), _rec("a", 1, 52.0), _rec("b", 0, 80.0)])
    md = to_markdown(rows, ["coverage_pct"])
    lines = md.strip().splitlines()
    assert lines[0] == "| config | n seeds | coverage_pct |"
    assert lines[2] == f"| a | 2 | 51.00 ± {T975[1]:.2f} |"
    assert lines[3] == "| b | 1 | 80.00 |"
    table = list(csv.DictReader(io.StringIO(to_csv(rows, ["coverage_pct"]))))
    assert table[0]["config"] == "a"
    assert float(table[0]["coverage_pct_mean"]) == pytest.approx(51.0)
    assert float(table[0]["coverage_pct_ci_low"]) == pytest.approx(51.0 - T975[1], rel=1e-6)
    assert float(table[0]["coverage_pct_ci_high"]) == pytest.approx(51.0 + T975[1], rel=1e-6)
    assert table[1]["coverage_pct_ci_low"] == "" and table[1]["coverage_pct_n"] == "1"


def test_bad_record_raises() -> None:
    with pytest.raises(KeyError, match="config"):
        aggregate_records([{"seed": 0}])
