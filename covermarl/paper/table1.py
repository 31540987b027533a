"""`covermarl reproduce table1`: the paper's Table 1 with seeds, CIs, planners and ablations.

Pipeline (everything resumable through the sweep's `result.json` files):

1. Sweep: the 8 configurations of Table 1 (`configs/paper/maddpg_pil_<setting>.yaml` and
   `ours_etr_<setting>.yaml` for the settings 10x10 w3, 10x10 w9, 20x20 w5, 20x20 w17) plus
   every ablation in `configs/paper/ablations/`, seeds 0..N-1, through `run_sweep`. Each trial
   trains, then evaluates its best checkpoint on the held-out maps of its setting:
   `evaluate_policy(..., seed=eval_seed)` with the same eval seed and episode count for every
   config, so all methods of a setting play exactly the same maps (held-out env seeds are
   `eval_seeds(eval_seed, n)`, disjoint from every training seed and from the maps training
   picks `best.pt` on, `eval_seeds(config.eval.seed, ...)`: the two base seeds must differ).
2. Planners: random, frontier, greedy and darp on the same maps of each setting, as trials of
   the same engine (`<out>/planners/<planner>_<setting>/seed_0`).
3. `table1.md`: per setting, our held-out coverage as mean ± 95% CI across training seeds
   (Student-t over the per-seed means) of the greedy and of the sampled policy (each trial
   evaluates both, `heldout.json` / `heldout_sampled.json`) next to the paper's figure; planner
   rows (mean ± CI
   over episodes); per-setting detail tables with makespans (steps to 95 / 100 % over the
   episodes that reached it, censored counts, the lower bound ceil((free - k) / k)), overlap and
   collisions; pictures: coverage-vs-step curves per setting and visitation heatmaps of the
   learned policies (paper Figures 4a and 5a), under `<out>/figures/`.

`--quick` is a smoke budget (1 seed, a few episodes, tiny evaluation, small batches) applied
as `key=value` overrides on the same configs, so the whole pipeline runs in minutes on 2
cores; its numbers mean nothing.
"""

from __future__ import annotations

import functools
import json
import math
import platform
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covermarl.config_io import ConfigError, configs_dir, load_yaml, to_dict
from covermarl.env.config import EnvConfig
from covermarl.errors import CovermarlError
from covermarl.evaluation.metrics import lower_bound_steps
from covermarl.io import write_json_atomic, write_text_atomic
from covermarl.planners import PLANNERS
from covermarl.runs.aggregate import Stat, format_stat, stat_of
from covermarl.runs.sweep import (
    SweepResult,
    run_sweep,
    train_trial,
)

SETTINGS: tuple[str, ...] = ("10x10_w3", "10x10_w9", "20x20_w5", "20x20_w17")
"""Table 1's columns: grid and observation window."""

PAPER: dict[str, dict[str, float]] = {
    "maddpg_pil": {"10x10_w3": 56.47, "10x10_w9": 65.88, "20x20_w5": 50.88, "20x20_w17": 35.67},
    "ours_etr": {"10x10_w3": 72.94, "10x10_w9": 86.24, "20x20_w5": 85.94, "20x20_w17": 90.66},
}
"""Coverage % of the paper's Table 1 per method family and setting."""

METHOD_LABELS = {"maddpg_pil": "MADDPG (PIL)", "ours_etr": "Our approach (ETR)"}
"""Row names of the two Table 1 families."""

HELDOUT_FILE = "heldout.json"
"""The held-out evaluation report each reproduce trial writes into its run folder."""

HELDOUT_SAMPLED_FILE = "heldout_sampled.json"
"""The same held-out evaluation of the stochastic (sampled masked softmax) policy."""

VARIANTS: dict[str, tuple[str, str]] = {
    "greedy": ("summary", "heldout"),
    "sampled": ("summary_sampled", "heldout_sampled"),
}
"""Policy variant -> (summary key, report-path key) in a reproduce trial's result."""

QUICK_OVERRIDES: tuple[str, ...] = (
    "train.episodes=4",
    "train.num_envs=2",
    "train.warmup_steps=64",
    "train.eval_every=0",
    "train.eval_episodes=1",
    "train.checkpoint_every=1000000",
    "replay.capacity=2048",
    "replay.batch_size=8",
    "replay.seq_len=4",
    "replay.burn_in=2",
)
"""`--quick`: the smallest budget that still goes through every stage of a training run."""

QUICK_EVAL_EPISODES = 2
"""`--quick`: held-out episodes per setting."""


@dataclass(frozen=True)
class Table1Result:
    """What `reproduce_table1` made: the table's path and how many trials failed."""

    path: Path
    """`<out>/table1.md`."""
    failed: int
    """Failed training and planner trials (the command exits 1 when > 0)."""


class ReproduceError(CovermarlError, RuntimeError):
    """The reproduction cannot run: missing configs, or a stage produced nothing to report."""


@dataclass(frozen=True)
class ConfigEntry:
    """One trained configuration of the reproduction."""

    path: Path
    """Its YAML file."""
    name: str
    """File stem (sweep folder name)."""
    family: str
    """`maddpg_pil`, `ours_etr` or `ablation`."""
    setting: str
    """`<H>x<W>_w<window>` of its environment."""
    env: EnvConfig
    """Its environment section (overrides applied)."""
    selection_seed: int
    """Its `eval.seed`: the base seed of the maps training picks `best.pt` on."""


# --------------------------------------------------------------------------- configs


def setting_of(env: EnvConfig) -> str:
    """`<H>x<W>_w<window>`, the setting key of an environment."""
    return f"{env.height}x{env.width}_w{env.window}"


def table1_configs(
    paper_dir: str | Path | None = None,
    overrides: Sequence[str] = (),
    settings: Sequence[str] | None = None,
) -> list[ConfigEntry]:
    """The Table 1 configs (settings order, MADDPG first) then the ablations (sorted).

    Each is loaded with `overrides` applied (as its trials will be). `settings` keeps only
    those settings (default: all four), ablations included. Raises `ReproduceError` naming any
    missing Table 1 config or unknown setting.
    """
    from covermarl.training.config import load_experiment_config

    keep = list(SETTINGS) if settings is None else list(settings)
    unknown = sorted(set(keep) - set(SETTINGS))
    if unknown or not keep:
        raise ReproduceError(f"unknown settings {unknown or keep}; settings: {list(SETTINGS)}")
    root = Path(paper_dir) if paper_dir is not None else configs_dir() / "paper"
    found: list[tuple[Path, str]] = []
    missing = []
    for setting in [s for s in SETTINGS if s in keep]:
        for family in ("maddpg_pil", "ours_etr"):
            path = root / f"{family}_{setting}.yaml"
            if path.is_file():
                found.append((path, family))
            else:
                missing.append(str(path))
    if missing:
        raise ReproduceError(f"Table 1 configs missing: {missing}")
    found += [(p, "ablation") for p in sorted((root / "ablations").glob("*.yaml"))]
    entries = []
    for path, family in found:
        cfg = load_experiment_config(path, list(overrides))
        entry = ConfigEntry(path, path.stem, family, setting_of(cfg.env), cfg.env, cfg.eval.seed)
        if family != "ablation" and not path.stem.endswith(entry.setting):
            raise ReproduceError(f"{path}: its env is {entry.setting}, not the file's setting")
        if entry.setting in keep:
            entries.append(entry)
    return entries


def _map_fields(env: EnvConfig) -> dict[str, Any]:
    """The env fields that decide the maps and the episode (not what agents observe)."""
    d = to_dict(env)
    for key in ("observation", "window"):
        d.pop(key)
    return d


def setting_envs(entries: Sequence[ConfigEntry]) -> dict[str, EnvConfig]:
    """Per setting, the env the planners play (the `ours_etr` one, else the first config's).

    Raises `ReproduceError` when configs of one setting would generate different maps or
    rewards (everything but the observation kind must agree, else "same maps" is false).
    """
    envs: dict[str, EnvConfig] = {}
    for entry in entries:
        ref = envs.get(entry.setting)
        if ref is None or entry.family == "ours_etr":
            envs[entry.setting] = entry.env
        if ref is not None and _map_fields(ref) != _map_fields(entry.env):
            diff = sorted(k for k, v in _map_fields(ref).items() if _map_fields(entry.env)[k] != v)
            raise ReproduceError(
                f"{entry.path}: env differs from the other {entry.setting} configs in {diff}; "
                "the methods of a setting must play the same maps"
            )
    return envs


def check_selection_maps(entries: Sequence[ConfigEntry], eval_seed: int) -> None:
    """Raise `ReproduceError` if a config picks `best.pt` on the table's held-out maps.

    Training's periodic evaluation plays `eval_seeds(config.eval.seed, ...)`; the table plays
    `eval_seeds(eval_seed, ...)`. Equal base seeds would share maps (selection on the test set).
    """
    for e in entries:
        if e.selection_seed == eval_seed:
            raise ReproduceError(
                f"{e.path}: eval.seed = {eval_seed} is also the table's eval seed, so best.pt "
                "would be chosen on the test maps; pass another --eval-seed"
            )


# --------------------------------------------------------------------------- trials


def reproduce_trial(
    config_path: str,
    seed: int,
    run_dir: str,
    overrides: tuple[str, ...],
    eval_episodes: int = 50,
    eval_seed: int = 1,
) -> dict[str, Any]:
    """Train (see `train_trial`), then evaluate the best checkpoint on the setting's maps.

    Both policies of the checkpoint play the same maps (same `eval_seed`, `eval_episodes`):
    greedy (masked argmax), report with per-episode curves and visit maps in
    `<run_dir>/heldout.json`, and sampled (masked softmax, seeded by the checkpoint), report
    in `<run_dir>/heldout_sampled.json`. The returned `summary` is the greedy report's summary
    (so the sweep aggregates held-out metrics of the shared maps, not the config's own final
    evaluation); `summary_sampled` is the sampled one's.
    """
    from covermarl.evaluation.evaluate import evaluate_policy
    from covermarl.training.checkpoint import load_policy

    t0 = time.perf_counter()
    result = train_trial(config_path, seed, run_dir, overrides, final_eval=False)
    name = f"{Path(config_path).stem}/seed_{seed}"
    for variant, fname in (("greedy", HELDOUT_FILE), ("sampled", HELDOUT_SAMPLED_FILE)):
        policy, env = load_policy(run_dir, greedy=variant == "greedy")
        report = evaluate_policy(
            policy,
            env,
            eval_episodes,
            seed=eval_seed,
            policy_name=name if variant == "greedy" else f"{name}/sampled",
            keep_episodes=True,
            record_visits=True,
        )
        write_json_atomic(Path(run_dir) / fname, report)
        summary_key, report_key = VARIANTS[variant]
        result[summary_key] = _scalar_summary(report["summary"])
        result[report_key] = str(Path(run_dir) / fname)
    result["trial_wall_s"] = time.perf_counter() - t0
    return result


def planner_trial(
    config_path: str,
    seed: int,
    run_dir: str,
    overrides: tuple[str, ...],
    eval_episodes: int = 50,
    eval_seed: int = 1,
) -> dict[str, Any]:
    """Evaluate a classical planner on the maps of a setting.

    `config_path` is a planner file `{"planner": name, "env": {...}}` (see
    `write_planner_files`); the planner is seeded with `seed`.
    """
    from covermarl.evaluation.evaluate import evaluate_policy
    from covermarl.planners import make_planner

    if overrides:
        raise ValueError(f"planner trials take no overrides, got {list(overrides)}")
    data = load_yaml(config_path)
    planner = data.get("planner")
    if not isinstance(planner, str):
        raise ConfigError(f"{config_path}: a planner file needs a 'planner' name")
    env = EnvConfig.from_dict(data.get("env", {}))
    t0 = time.perf_counter()
    report = evaluate_policy(
        make_planner(planner, env, seed),
        env,
        eval_episodes,
        seed=eval_seed,
        policy_name=planner,
        keep_episodes=True,
        record_visits=True,
    )
    write_json_atomic(Path(run_dir) / HELDOUT_FILE, report)
    return {
        "planner": planner,
        "summary": _scalar_summary(report["summary"]),
        "heldout": str(Path(run_dir) / HELDOUT_FILE),
        "trial_wall_s": time.perf_counter() - t0,
    }


def write_planner_files(envs: Mapping[str, EnvConfig], folder: Path) -> dict[tuple[str, str], Path]:
    """One file `<planner>_<setting>.yaml` per planner and setting; (planner, setting) -> path."""
    paths = {}
    for s, env in envs.items():
        for name in PLANNERS:
            path = folder / f"{name}_{s}.yaml"
            write_text_atomic(path, _yaml({"planner": name, "env": to_dict(env)}))
            paths[(name, s)] = path
    return paths


def _scalar_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The summary without the (long) coverage curve."""
    return {k: v for k, v in summary.items() if k != "coverage_curve"}


# --------------------------------------------------------------------------- tables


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


def _cov_cell(res: MethodResult | None) -> str:
    if res is None or res.n_trials == 0:
        return "–"
    cell = format_stat(res.coverage)
    return cell + (f" ({res.n_failed} failed)" if res.n_failed else "")


def _diff_cell(res: MethodResult | None, paper: float | None) -> str:
    """Our mean minus the paper's figure, in percentage points."""
    if res is None or paper is None or res.n_trials == 0 or math.isnan(res.coverage.mean):
        return "–"
    return f"{res.coverage.mean - paper:+.2f}"


def render_table1(
    learned: Mapping[str, Mapping[str, MethodResult]],
    planners: Mapping[str, Mapping[str, MethodResult]],
    lower_bounds: Mapping[str, int],
    header: str,
    figures: Mapping[str, list[str]],
    sampled: Mapping[str, Mapping[str, MethodResult]] | None = None,
) -> str:
    """The Markdown of table1.md.

    learned: setting -> config name -> result (greedy policy; family order as given);
    planners: setting -> planner -> result; lower_bounds: setting -> ceil((free - k) / k);
    figures: setting -> relative picture paths; sampled: setting -> Table 1 config name ->
    result of the sampled policy (rows "<family>, sampled, this code"; missing: "–").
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
    for name in PLANNERS:
        row = [_cov_cell(planners.get(s, {}).get(name)) for s in settings]
        lines.append(f"| planner: {name} | " + " | ".join(row) + " |")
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
        rows: list[tuple[str, MethodResult, bool]] = [
            *((name, res, True) for name, res in learned[s].items()),
            *((name, res, True) for name, res in sampled.get(s, {}).items()),
            *((name, res, False) for name, res in planners.get(s, {}).items()),
        ]
        for _, res, is_learned in rows:
            n = f"{res.n_trials} seeds" if is_learned else f"{len(res.episodes)} ep"
            lines.append(
                "| "
                + " | ".join(
                    [
                        res.label,
                        n,
                        _cov_cell(res),
                        _mean_cell(res.episodes, "coverage_pct_half"),
                        makespan_cell(res.episodes, 95),
                        makespan_cell(res.episodes, 100),
                        str(lower_bounds[s]),
                        _mean_cell(res.episodes, "overlap_ratio", 3),
                        _mean_cell(res.episodes, "collisions", 2),
                    ]
                )
                + " |"
            )
        if figures.get(s):
            lines += ["", " ".join(f"![{Path(f).stem}]({f})" for f in figures[s])]
    return "\n".join(lines) + "\n"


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


# --------------------------------------------------------------------------- the pipeline


def reproduce_table1(
    out_dir: str | Path,
    seeds: int | None = None,
    episodes: int | None = None,
    eval_episodes: int = 50,
    eval_seed: int = 1,
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    quick: bool = False,
    overrides: Sequence[str] = (),
    paper_dir: str | Path | None = None,
    progress: bool = True,
    command: str | None = None,
    settings: Sequence[str] | None = None,
) -> Table1Result:
    """Run the whole Table 1 reproduction into `out_dir`; returns table1.md's path and the
    number of failed trials (from the sweep results).

    seeds: training seeds 0..seeds-1 per config (default 3; quick: 1). episodes: overrides
    `train.episodes`.
    eval_episodes / eval_seed: the held-out maps every method of a setting plays. quick: the
    smoke budget (1 seed, QUICK_OVERRIDES, QUICK_EVAL_EPISODES) unless set explicitly.
    overrides: further `key=value` for every trained config (after the quick ones).
    settings: run only these of SETTINGS (default all; the table then has only their columns).
    """
    if seeds is None:
        seeds = 1 if quick else 3
    if seeds < 1:
        raise ReproduceError(f"seeds must be >= 1, got {seeds}")
    if eval_episodes < 1:
        raise ReproduceError(f"eval_episodes must be >= 1, got {eval_episodes}")
    out = Path(out_dir)
    t0 = time.perf_counter()
    commit = _git_commit()  # before the long part: the code this run started with
    all_overrides = [*(QUICK_OVERRIDES if quick else ()), *overrides]
    if episodes is not None:
        all_overrides.append(f"train.episodes={int(episodes)}")
    entries = table1_configs(paper_dir, all_overrides, settings)
    envs = setting_envs(entries)
    check_selection_maps(entries, eval_seed)
    sweep = run_sweep(
        [str(e.path) for e in entries],
        list(range(seeds)),
        out / "sweep",
        engine=engine,
        trial_fn=functools.partial(
            reproduce_trial, eval_episodes=eval_episodes, eval_seed=eval_seed
        ),
        workers=workers,
        address=address,
        overrides=all_overrides,
        progress=progress,
    )
    # planners: one trial per (planner, setting), all in one pool
    planner_files = write_planner_files(envs, out / "settings")
    planner_sweep = run_sweep(
        [str(p) for p in planner_files.values()],
        [0],
        out / "planners",
        engine=engine,
        trial_fn=functools.partial(planner_trial, eval_episodes=eval_episodes, eval_seed=eval_seed),
        workers=workers,
        address=address,
        progress=progress,
    )

    settings = [s for s in SETTINGS if s in envs] + sorted(s for s in envs if s not in SETTINGS)
    learned: dict[str, dict[str, MethodResult]] = {s: {} for s in settings}
    sampled: dict[str, dict[str, MethodResult]] = {s: {} for s in settings}
    for e in entries:
        recs = [r for r in sweep.records if r["config"] == e.name]
        label = METHOD_LABELS.get(e.family, f"ablation: {e.name}")
        learned[e.setting][e.name] = method_result(label, recs, across="seeds")
        if e.family in METHOD_LABELS:
            sampled[e.setting][e.name] = method_result(
                f"{label}, sampled, this code", recs, across="seeds", variant="sampled"
            )
    planners: dict[str, dict[str, MethodResult]] = {s: {} for s in settings}
    for (name, s), p in planner_files.items():
        recs = [r for r in planner_sweep.records if r["config"] == p.stem]
        planners[s][name] = method_result(f"planner: {name}", recs, across="episodes")
    lower_bounds = {
        s: lower_bound_steps(envs[s].free_cell_count(), envs[s].n_agents) for s in settings
    }
    figures: dict[str, list[str]] = {}
    for s in settings:
        methods = {**learned[s], **planners[s]}
        abl = [e.name for e in entries if e.setting == s and e.family == "ablation"]
        paths = write_figures(s, methods, list(learned[s]), out / "figures", ablations=abl)
        figures[s] = [str(p.relative_to(out)) for p in paths]

    n_failed = sweep.count("failed") + planner_sweep.count("failed")
    train_eps = sorted({n for n in map(_episodes_of, sweep.records) if n is not None})
    header = "\n".join(
        [
            "# Table 1 reproduction" + (" (--quick smoke budget: numbers mean nothing)" * quick),
            "",
            f"- command: `{command or 'reproduce_table1(...)'}`",
            f"- budget: {seeds} training seed(s) per config; training episodes per run: "
            f"{', '.join(map(str, train_eps)) or 'n/a'}; overrides: "
            f"`{' '.join(all_overrides) or 'none'}`",
            f"- held-out evaluation: {eval_episodes} episodes per method and setting, eval seed "
            f"{eval_seed} (env seeds `eval_seeds({eval_seed}, {eval_episodes})`, the same maps "
            "for every method of a setting)",
            f"- machine: {platform.machine()}, {_cpu_count()} CPU cores, {platform.system()}, "
            f"Python {platform.python_version()}, torch {_torch_version()}; engine {engine}",
            f"- code: git {commit}",
            f"- wall clock of this invocation: {time.perf_counter() - t0:.0f} s; trial time "
            f"summed over all {len(sweep.records) + len(planner_sweep.records)} trials (cached "
            f"ones included, as first run): {_trial_seconds(sweep, planner_sweep):.0f} s"
            + (f"; {n_failed} trial(s) failed (see sweep/trials.json)" if n_failed else ""),
        ]
    )
    text = render_table1(learned, planners, lower_bounds, header, figures, sampled)
    path = out / "table1.md"
    write_text_atomic(path, text)
    return Table1Result(path, n_failed)


def _trial_seconds(*sweeps: SweepResult) -> float:
    """Sum of the trials' own wall times (`result.wall_s` of training + evaluation, or the
    record's wall time), read back from cached results too."""
    total = 0.0
    for sw in sweeps:
        for rec in sw.records:
            res = rec.get("result") or {}
            value = res.get("trial_wall_s", res.get("wall_s", rec.get("wall_s")))
            if isinstance(value, int | float):
                total += float(value)
    return total


def _episodes_of(rec: Mapping[str, Any]) -> int | None:
    res = rec.get("result") or {}
    value = res.get("episodes")
    return int(value) if isinstance(value, int) else None


def _torch_version() -> str:
    import torch

    return str(torch.__version__)


def _git_commit() -> str:
    """The checkout's commit (with `+dirty` for local changes), or `unknown`."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        )
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "covermarl"],
            cwd=root,
            capture_output=True,
            text=True,
        )
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def _cpu_count() -> int:
    import os

    return os.cpu_count() or 1


def _yaml(obj: Any) -> str:
    import yaml

    return yaml.safe_dump(obj, sort_keys=False)


# --------------------------------------------------------------------------- CLI
