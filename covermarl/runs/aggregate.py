"""Across-seed aggregation of sweep trials: mean and Student-t 95% CI, Markdown and CSV.

A trial's result is a JSON object whose `summary` maps metric names to `{"mean": x, ...}` (the
`summary` of an `evaluate_policy` report); other numeric top-level entries (`best_eval_coverage`,
`wall_s`) count as metrics too. Per config, each seed contributes one value per metric (its
held-out mean), and the table reports the mean over seeds with the interval
mean ± t_{0.975, n-1} · s / sqrt(n) (s: sample standard deviation, ddof = 1; see
`covermarl.evaluation.stats`). One seed gives no interval (empty cells, `null` in JSON). A metric
a seed could not measure (a censored makespan reported as `null`) is left out for that seed, so
each metric carries its own n.

Everything here is pure: lists of records in, rows and strings out. The sweep writes the files.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from covermarl.evaluation.stats import CONFIDENCE, mean_ci, none_if_nan

KEY_METRICS: tuple[str, ...] = (
    "coverage_pct",
    "coverage_pct_half",
    "steps_to_95",
    "steps_to_100",
    "overlap_ratio",
    "collisions",
    "return",
)
"""Metrics the aggregate tables show first, when present (held-out coverage leads)."""


@dataclass(frozen=True)
class Stat:
    """Mean and t interval of one metric over seeds."""

    mean: float
    """Mean over the seeds that measured the metric (NaN when none did)."""
    low: float
    """Lower bound of the 95% interval (NaN when n < 2)."""
    high: float
    """Upper bound of the 95% interval (NaN when n < 2)."""
    n: int
    """Seeds that measured the metric."""

    @property
    def half_width(self) -> float:
        """(high - low) / 2; NaN when there is no interval."""
        return (self.high - self.low) / 2.0

    def to_json(self) -> dict[str, Any]:
        """`{"mean", "ci95": [low, high], "n"}` with NaN written as null."""
        return {
            "mean": none_if_nan(self.mean),
            "ci95": [none_if_nan(self.low), none_if_nan(self.high)],
            "n": self.n,
        }


@dataclass(frozen=True)
class AggregateRow:
    """One config's aggregate over its seeds."""

    config: str
    """Config name (the file stem)."""
    n_seeds: int
    """Trials of this config that finished (failed ones are not counted)."""
    n_failed: int
    """Trials of this config that failed."""
    stats: Mapping[str, Stat]
    """Metric name -> statistic over the finished seeds."""


def _number(value: Any) -> float | None:
    """A finite float out of a metric value (`{"mean": x}` or a bare number), else None."""
    if isinstance(value, Mapping):
        value = value.get("mean")
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def seed_metrics(result: Mapping[str, Any]) -> dict[str, float]:
    """Metric name -> one seed's value: `summary[m]["mean"]` and numeric top-level entries.

    Summary entries win over top-level ones of the same name; null or non-numeric values are
    skipped (a censored makespan measured on no episode).
    """
    out: dict[str, float] = {}
    for key, value in result.items():
        if key == "summary":
            continue
        x = _number(value)
        if x is not None and not isinstance(value, Mapping):
            out[key] = x
    summary = result.get("summary") or {}
    if not isinstance(summary, Mapping):
        raise TypeError(f"result summary must be a mapping, got {type(summary).__name__}")
    for key, value in summary.items():
        x = _number(value)
        if x is not None:
            out[key] = x
    return out


def stat_of(values: Sequence[float], confidence: float = CONFIDENCE) -> Stat:
    """`Stat` of values (n,) with a Student-t interval at `confidence`."""
    mean, low, high = mean_ci(list(values), confidence)
    return Stat(mean=mean, low=low, high=high, n=len(values))


def aggregate_records(
    records: Iterable[Mapping[str, Any]], confidence: float = CONFIDENCE
) -> list[AggregateRow]:
    """Group trial records by `config` and aggregate each metric over seeds.

    records: objects with `config` (name), `status` ("done", "cached" or "failed") and, when
    finished, `result` (the trial's result object). Rows keep the configs' first-seen order.
    """
    by_config: dict[str, list[Mapping[str, Any]]] = {}
    for rec in records:
        if "config" not in rec or "status" not in rec:
            raise KeyError(f"trial record needs 'config' and 'status', got keys {sorted(rec)}")
        by_config.setdefault(str(rec["config"]), []).append(rec)
    rows = []
    for config, recs in by_config.items():
        finished = [r for r in recs if r["status"] in ("done", "cached")]
        values: dict[str, list[float]] = {}
        for rec in finished:
            for key, x in seed_metrics(rec.get("result") or {}).items():
                values.setdefault(key, []).append(x)
        stats = {key: stat_of(xs, confidence) for key, xs in values.items()}
        rows.append(
            AggregateRow(
                config=config,
                n_seeds=len(finished),
                n_failed=len(recs) - len(finished),
                stats=stats,
            )
        )
    return rows


def metric_columns(rows: Sequence[AggregateRow], metrics: Sequence[str] | None = None) -> list[str]:
    """The metric columns to show: `metrics` if given, else KEY_METRICS present, then the rest."""
    if metrics is not None:
        return list(metrics)
    present: list[str] = []
    for row in rows:
        for key in row.stats:
            if key not in present:
                present.append(key)
    first = [m for m in KEY_METRICS if m in present]
    return first + sorted(m for m in present if m not in first)


def format_stat(stat: Stat | None, digits: int = 2) -> str:
    """`mean ± half` (`mean` alone for one seed, `–` for no value)."""
    if stat is None or math.isnan(stat.mean):
        return "–"
    if math.isnan(stat.half_width):
        return f"{stat.mean:.{digits}f}"
    return f"{stat.mean:.{digits}f} ± {stat.half_width:.{digits}f}"


def to_markdown(rows: Sequence[AggregateRow], metrics: Sequence[str] | None = None) -> str:
    """A Markdown table: config, n seeds (failed), then `mean ± 95% CI half width` per metric."""
    cols = metric_columns(rows, metrics)
    header = ["config", "n seeds", *cols]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---"] * 2 + ["---:"] * len(cols)) + "|",
    ]
    for row in rows:
        seeds = f"{row.n_seeds}" + (f" ({row.n_failed} failed)" if row.n_failed else "")
        cells = [row.config, seeds, *(format_stat(row.stats.get(m)) for m in cols)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_csv(rows: Sequence[AggregateRow], metrics: Sequence[str] | None = None) -> str:
    """CSV with columns config, n_seeds, n_failed and `<m>_mean, <m>_ci_low, <m>_ci_high, <m>_n`.

    Missing values are empty cells.
    """
    cols = metric_columns(rows, metrics)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    header = ["config", "n_seeds", "n_failed"]
    for m in cols:
        header += [f"{m}_mean", f"{m}_ci_low", f"{m}_ci_high", f"{m}_n"]
    writer.writerow(header)
    for row in rows:
        line: list[Any] = [row.config, row.n_seeds, row.n_failed]
        for m in cols:
            stat = row.stats.get(m)
            if stat is None:
                line += ["", "", "", 0]
            else:
                line += [
                    *("" if math.isnan(v) else repr(v) for v in (stat.mean, stat.low, stat.high)),
                    stat.n,
                ]
        writer.writerow(line)
    return buf.getvalue()


def rows_to_json(rows: Sequence[AggregateRow]) -> list[dict[str, Any]]:
    """Rows as JSON objects: config, n_seeds, n_failed, metrics {name: Stat.to_json()}."""
    return [
        {
            "config": row.config,
            "n_seeds": row.n_seeds,
            "n_failed": row.n_failed,
            "metrics": {k: s.to_json() for k, s in row.stats.items()},
        }
        for row in rows
    ]
