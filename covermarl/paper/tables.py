"""The Markdown and pictures of `table1.md`: rows from sweep trials and from run summaries.

A row is either a `MethodResult` (held-out reports of this invocation's trials, episodes
pooled) or a `SummaryRow` (`covermarl.paper.summary_rows`: built from committed summaries,
scalar statistics only, so its detail cells come from the summaries' means, intervals and
counts). Both render the same cells.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covermarl.paper.summary_rows import SummaryRow, SummaryTables
from covermarl.planners import PLANNERS
from covermarl.runs.aggregate import Stat, format_stat, stat_of

PAPER: dict[str, dict[str, float]] = {
    "maddpg_pil": {"10x10_w3": 56.47, "10x10_w9": 65.88, "20x20_w5": 50.88, "20x20_w17": 35.67},
    "ours_etr": {"10x10_w3": 72.94, "10x10_w9": 86.24, "20x20_w5": 85.94, "20x20_w17": 90.66},
}
"""Coverage % of the paper's Table 1 per method family and setting."""

METHOD_LABELS = {"maddpg_pil": "MADDPG (PIL)", "ours_etr": "Our approach (ETR)"}
"""Row names of the two Table 1 families."""

VARIANTS: dict[str, tuple[str, str]] = {
    "greedy": ("summary", "heldout"),
    "sampled": ("summary_sampled", "heldout_sampled"),
}
"""Policy variant -> (summary key, report-path key) in a reproduce trial's result."""

SUMMARY_METHODS: tuple[str, ...] = ("mappo", "ippo", "peer")
"""Methods whose Table 1 rows come from committed summaries, in row order."""


@dataclass
class MethodResult:
    """One method on one setting: its held-out episodes pooled over its trials."""

    label: str
    """Row name."""
    coverage: Stat
    """Coverage %: across training seeds (learned) or across episodes (planners)."""
    episodes: list[dict[str, Any]]
    """Every held-out episode object of every finished trial (pooled)."""
    visits: np.ndarray | None
    """(H,W) mean final visits over trials, or None."""
    static: np.ndarray | None
    """(H,W) fraction of episodes where the cell was an obstacle, or None."""
    n_trials: int
    """Finished trials (seeds) behind the row."""
    n_failed: int
    """Failed trials of the row."""


Row = MethodResult | SummaryRow
"""A rendered row: from this invocation's trials, or from run summaries."""


def _load_reports(
    records: Sequence[Mapping[str, Any]], variant: str = "greedy"
) -> list[dict[str, Any]]:
    """The held-out reports of `variant` of the finished records that have one."""
    summary_key, report_key = VARIANTS[variant]
    reports = []
    for rec in records:
        res = rec.get("result")
        # a trial cached from before the sampled evaluation existed has no sampled keys
        if rec["status"] == "failed" or not res or summary_key not in res or report_key not in res:
            continue
        path = Path(res[report_key])
        if not path.is_file():  # run folder on another machine (Ray cluster without NFS)
            continue
        reports.append(json.loads(path.read_text()))
    return reports


def method_result(
    label: str, records: Sequence[Mapping[str, Any]], across: str, variant: str = "greedy"
) -> MethodResult:
    """Pool the held-out reports of `records`; `across` = "seeds" or "episodes" for the CI.

    variant: which policy's reports (a key of VARIANTS): "greedy" (`summary`, heldout.json)
    or "sampled" (`summary_sampled`, heldout_sampled.json); records without it are skipped,
    so a row whose trials all lack it has `n_trials == 0` (rendered "–").
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown policy variant {variant!r}; variants: {list(VARIANTS)}")
    reports = _load_reports(records, variant)
    episodes = [ep for rep in reports for ep in rep["episodes"]]
    if across == "seeds":
        coverage = stat_of([float(rep["summary"]["coverage_pct"]["mean"]) for rep in reports])
    else:
        coverage = stat_of([float(ep["coverage_pct"]) for ep in episodes])
    with_visits = [rep for rep in reports if "visits" in rep]
    visits = static = None
    if with_visits:
        visits = np.mean([np.asarray(r["visits"]["mean"]) for r in with_visits], axis=0)
        static = np.mean([np.asarray(r["visits"]["static_fraction"]) for r in with_visits], 0)
    n_failed = sum(1 for r in records if r["status"] == "failed")
    return MethodResult(label, coverage, episodes, visits, static, len(reports), n_failed)


def makespan_cell(episodes: Sequence[Mapping[str, Any]], level: int) -> str:
    """`mean ± half (c/N censored)` of steps to `level`% over the episodes that reached it."""
    if not episodes:
        return "–"
    reached = [float(ep[f"steps_to_{level}"]) for ep in episodes if ep[f"reached_{level}"]]
    censored = len(episodes) - len(reached)
    value = format_stat(stat_of(reached), digits=1) if reached else "never"
    return f"{value} ({censored}/{len(episodes)} censored)"


def _mean_cell(episodes: Sequence[Mapping[str, Any]], key: str, digits: int = 2) -> str:
    if not episodes:
        return "–"
    return format_stat(stat_of([float(ep[key]) for ep in episodes]), digits)


def coverage_curve(
    episodes: Sequence[Mapping[str, Any]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, low, high) coverage % per step over pooled episodes, each (T+1,)."""
    from covermarl.evaluation.stats import mean_ci_columns

    curves = np.asarray([ep["coverage_curve"] for ep in episodes], dtype=np.float64)
    return mean_ci_columns(curves)


def empty_result(label: str) -> MethodResult:
    """A row with no finished trial (rendered "–")."""
    return MethodResult(label, stat_of([]), [], None, None, 0, 0)


def _cov_cell(res: Row | None) -> str:
    if res is None or res.n_trials == 0:
        return "–"
    cell = format_stat(res.coverage)
    return cell + (f" ({res.n_failed} failed)" if res.n_failed else "")


def _summary_cov_cell(row: SummaryRow | None) -> str:
    """Coverage with its number of seeds: `96.86 ± 0.62 (1 seed)`."""
    if row is None:
        return "–"
    n = row.n_trials
    return f"{format_stat(row.coverage)} ({n} seed{'s' * (n != 1)})"


def _diff_cell(res: Row | None, paper: float | None) -> str:
    """Our mean minus the paper's figure, in percentage points."""
    if res is None or paper is None or res.n_trials == 0 or math.isnan(res.coverage.mean):
        return "–"
    return f"{res.coverage.mean - paper:+.2f}"


def _stat_cell(row: SummaryRow, key: str, digits: int = 2) -> str:
    stat = row.stats.get(key)
    return "–" if stat is None else format_stat(stat, digits)


def _makespan_stat_cell(row: SummaryRow, level: int) -> str:
    """`makespan_cell` from a summary row's pooled statistic and censored counts."""
    key = f"steps_to_{level}"
    stat = row.stats.get(key)
    if stat is None:
        return "–"
    censored, total = row.censored[key]
    value = "never" if stat.n == 0 else format_stat(stat, digits=1)
    return f"{value} ({censored}/{total} censored)"


def _detail_cells(res: Row, learned: bool) -> list[str]:
    """n, coverage %, at T/2, steps to 95 % and 100 %, overlap ratio, collisions."""
    if isinstance(res, SummaryRow):
        if not learned:
            n = f"{res.censored['coverage_pct'][1]} ep"
        else:
            n = res.seeds_cell if res.method in SUMMARY_METHODS else f"{res.n_trials} seeds"
        return [
            n,
            _cov_cell(res),
            _stat_cell(res, "coverage_pct_half"),
            _makespan_stat_cell(res, 95),
            _makespan_stat_cell(res, 100),
            _stat_cell(res, "overlap_ratio", 3),
            _stat_cell(res, "collisions", 2),
        ]
    return [
        f"{res.n_trials} seeds" if learned else f"{len(res.episodes)} ep",
        _cov_cell(res),
        _mean_cell(res.episodes, "coverage_pct_half"),
        makespan_cell(res.episodes, 95),
        makespan_cell(res.episodes, 100),
        _mean_cell(res.episodes, "overlap_ratio", 3),
        _mean_cell(res.episodes, "collisions", 2),
    ]


def _summary_methods(extra: SummaryTables) -> list[str]:
    have = extra.methods()
    return [m for m in SUMMARY_METHODS if m in have] + [m for m in have if m not in SUMMARY_METHODS]


def render_table1(
    learned: Mapping[str, Mapping[str, Row]],
    planners: Mapping[str, Mapping[str, Row]],
    lower_bounds: Mapping[str, int],
    header: str,
    figures: Mapping[str, list[str]],
    sampled: Mapping[str, Mapping[str, Row]] | None = None,
    extra: SummaryTables | None = None,
    sources: Sequence[tuple[str, SummaryTables]] = (),
) -> str:
    """The Markdown of table1.md.

    learned: setting -> config name -> result (greedy policy; family order as given);
    planners: setting -> planner -> result; lower_bounds: setting -> ceil((free - k) / k);
    figures: setting -> relative picture paths; sampled: setting -> Table 1 config name ->
    result of the sampled policy (rows "<family>, sampled, this code"; missing: "–");
    extra: rows of the summary-only methods (MAPPO, IPPO, the peer), shipped-config rows in
    Table 1 and the detail tables; sources: (folder, rows) of every summary-built part, for
    the listing of which files count where (`summary_listing`).
    """
    settings = list(learned)
    sampled = sampled if sampled is not None else {}
    # (row-name infix, results) of the learned policy variants, greedy first
    variants = [("", learned), (", sampled", sampled)]
    cols = " | ".join(s.replace("_", " ") for s in settings)
    lines = [header, "", "## Coverage % on held-out maps (Table 1)", ""]
    lines += [f"| method | {cols} |", "|---|" + "---:|" * len(settings)]
    for family in ("maddpg_pil", "ours_etr"):
        paper = [f"{PAPER[family][s]:.2f}" if s in PAPER[family] else "–" for s in settings]
        lines.append(f"| {METHOD_LABELS[family]}, paper | " + " | ".join(paper) + " |")
        for infix, results in variants:
            mine = [results.get(s, {}).get(f"{family}_{s}") for s in settings]
            ours = [_cov_cell(res) for res in mine]
            pairs = zip(mine, settings, strict=True)
            diff = [_diff_cell(res, PAPER[family].get(s)) for res, s in pairs]
            name = f"| {METHOD_LABELS[family]}{infix}, this code"
            lines.append(f"{name} | " + " | ".join(ours) + " |")
            lines.append(f"{name} − paper | " + " | ".join(diff) + " |")
    extra_rows: dict[str, list[SummaryRow]] = {s: [] for s in settings}
    for method in _summary_methods(extra) if extra is not None else []:
        assert extra is not None
        for policy in ("greedy", "sampled"):
            row = [extra.row(s, method, policy) for s in settings]
            present = [r for r in row if r is not None]
            if not present:
                continue
            for s, r in zip(settings, row, strict=True):
                if r is not None:
                    extra_rows[s].append(r)
            cells = " | ".join(_summary_cov_cell(r) for r in row)
            lines.append(f"| {present[0].label}, shipped config | {cells} |")
    for name in PLANNERS:
        row_cells = [_cov_cell(planners.get(s, {}).get(name)) for s in settings]
        lines.append(f"| planner: {name} | " + " | ".join(row_cells) + " |")
    lines += [
        "",
        "Learned rows: mean ± 95% CI (Student-t) across training seeds of each seed's held-out "
        "mean coverage; planner rows: mean ± 95% CI across the same held-out episodes. The "
        "paper reports single numbers (no seeds, no intervals).",
        "",
        '"this code" rows run the trained actors greedily (masked argmax); "sampled" rows '
        "run the same checkpoints on the same maps sampling their masked softmax (the "
        "stochastic policy of training, which the paper's coverage \"recorded over 5000 "
        'episodes" measures); "–": no trial with that evaluation (e.g. cached from an older '
        "run).",
    ]
    if extra is not None:
        lines += [
            "",
            '"shipped config" rows come from committed run summaries (no training here): '
            "runs of the shipped config of that cell on the same held-out maps, mean ± 95% CI "
            "across their seeds (n in brackets); with one seed the interval is that run's, "
            "over its held-out maps. Which files count, and the runs of other configs: "
            '"Rows from run summaries" below.',
        ]
    for s in settings:
        lines += [
            "",
            f"## Setting {s.replace('_', ' ')}",
            "",
            f"Makespan lower bound ceil((free - k) / k) = {lower_bounds[s]} steps.",
            "",
            "| method | n | coverage % | coverage % at T/2 | steps to 95% | steps to 100% "
            "| lower bound | overlap ratio | collisions |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        rows: list[tuple[Row, bool]] = [
            *((res, True) for res in learned[s].values()),
            *((res, True) for res in sampled.get(s, {}).values()),
            *((res, True) for res in extra_rows[s]),
            *((res, False) for res in planners.get(s, {}).values()),
        ]
        for res, is_learned in rows:
            label = res.label + (", shipped config" if res in extra_rows[s] else "")
            detail = _detail_cells(res, is_learned)
            detail.insert(5, str(lower_bounds[s]))
            lines.append("| " + " | ".join([label, *detail]) + " |")
        if figures.get(s):
            lines += ["", " ".join(f"![{Path(f).stem}]({f})" for f in figures[s])]
    if sources:
        lines += ["", *summary_listing(sources, settings)]
    return "\n".join(lines) + "\n"


def summary_listing(
    sources: Sequence[tuple[str, SummaryTables]], settings: Sequence[str]
) -> list[str]:
    """Markdown lines saying which summary files count for which row, the rows of other
    configs, and the skipped files with the reason."""
    lines = [
        "## Rows from run summaries",
        "",
        "Rule (`covermarl.paper.summaries`): a summary counts for a cell when its env plays "
        "the cell's episodes (maps, team, obstacles, horizon, battery; its observation and "
        "reward fields are part of its variant) and it was evaluated on the table's eval "
        "seed; summaries of one "
        "method, cell and config variant (the config without seed, wall-clock cap, threads, "
        "progress-check and checkpoint cadence: `SUPERVISION`) are the seeds of one row; "
        "the variant of the shipped config is the Table 1 row, every other variant its own "
        "row below, never averaged with it.",
        "",
        "| row | setting | config digest | seeds | files | outside the variant, differs from "
        "the shipped config |",
        "|---|---|---|---|---|---|",
    ]
    other: list[SummaryRow] = []
    skipped: list[tuple[str, str]] = []
    for folder, tables in sources:
        for s in settings:
            for row in tables.shipped.get(s, {}).values():
                if row.policy != "greedy":
                    continue
                seeds = ", ".join(str(r.seed) for r in row.runs)
                files = "<br>".join(f"`{r.files}`" for r in row.runs)
                loose = "; ".join(row.loose) or "–"
                lines.append(
                    f"| {row.label} | {s.replace('_', ' ')} | {row.digest} | {seeds} | {files} "
                    f"| {loose} |"
                )
        other += tables.other
        skipped += [(f, f"{why} ({folder})") for f, why in tables.skipped]
    if other:
        lines += [
            "",
            "### Other configurations (not averaged with the shipped-config rows)",
            "",
            "| row | setting | coverage % | seeds | differs from the shipped config | files |",
            "|---|---|---:|---|---|---|",
        ]
        for row in other:
            differs = "; ".join(row.differs) if row.reference else "no shipped config"
            files = "<br>".join(f"`{r.files}`" for r in row.runs)
            lines.append(
                f"| {row.label} | {row.setting.replace('_', ' ')} | {_cov_cell(row)} "
                f"| {row.seeds_cell} | {differs} | {files} |"
            )
    if skipped:
        lines += ["", "### Summaries that count for no row", ""]
        lines += [f"- `{f}`: {why}" for f, why in skipped]
    return lines


def write_figures(
    setting: str,
    methods: Mapping[str, MethodResult],
    heatmap_for: Sequence[str],
    fig_dir: Path,
    ablations: Sequence[str] = (),
) -> list[Path]:
    """Coverage curves of `setting` (Table 1 methods and planners; the ablations next to
    the paper's framework in a second plot) and heatmaps of the `heatmap_for` methods."""
    from covermarl.viz import plots

    fig_dir.mkdir(parents=True, exist_ok=True)
    written = []
    nice = setting.replace("_", " ")
    groups = {
        f"coverage_{setting}.png": [m for m in methods if m not in ablations],
        f"coverage_{setting}_ablations.png": (
            [f"ours_etr_{setting}", *ablations] if ablations else []
        ),
    }
    for fname, names in groups.items():
        curves = {
            methods[m].label: coverage_curve(methods[m].episodes)
            for m in names
            if m in methods and methods[m].episodes
        }
        if curves:
            title = f"{nice}: coverage vs step (held-out, 95% CI)"
            written.append(plots.coverage_curves(curves, fig_dir / fname, title=title))
    for name in heatmap_for:
        res = methods.get(name)
        if res is None or res.visits is None or res.static is None:
            continue
        written.append(
            plots.visitation_heatmap(
                res.visits,
                res.static,
                fig_dir / f"heatmap_{setting}_{name}.png",
                title=f"{res.label} {setting.replace('_', ' ')}: mean visits",
            )
        )
    return written
