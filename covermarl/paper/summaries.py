"""Committed run summaries (`results/`) as Table 1 rows: schema, variants, seed aggregation.

Layout of a results folder (one small JSON per run; never checkpoints):

    ppo/**/*.json                     on-policy runs (MAPPO / IPPO), written by
                                      `python -m covermarl.training.on_policy ... --summary F`
    peers/<stem>.json                 a peer run: `benchmarks/sb3_maskable_ppo.py`'s summary.json
    peers/<stem>_heldout_seed<k>.json that peer's held-out evaluation on eval seed k
                                      (`{"eval_seed", "episodes", "policies": {"sb3:<model>":
                                      summary, "sb3:<model>:sampled": summary}}`)
    table1/*.json                     Table 1 trials of `covermarl reproduce table1`
    table1/planners/*.json            its planner trials (both exported to `<out>/summaries/`)

Every file is checked against its schema on loading; a malformed one raises `SummaryError`
naming the file and the field.

Which summaries count for a Table 1 cell (the rule):

1. The cell is the setting `<H>x<W>_w<window>` of the summary's env; the env must play the
   same held-out episodes as the table's env of that setting (`cells.episode_fields` equal:
   everything but the observation and reward fields, which belong to the method and so to
   its variant), else the file is skipped (listed with the reason).
2. Its held-out evaluation must be on the table's maps (base seed = the table's eval seed),
   else skipped (e.g. a peer's own evaluation on seed 0 when no `_heldout_seed1` file exists).
3. Its *variant* is its config (parsed with today's dataclasses, so keys added since take
   their defaults) without the supervision keys of `SUPERVISION` (the seed, wall-clock caps,
   threads, progress checks and checkpoint cadence: how a run was watched, not what it
   learned); `digest` is a hash of it. Summaries of one method, cell and variant are the seeds
   of one row (mean and 95% t interval over the seeds; one seed: that run's interval over its
   held-out maps). The same seed twice in one row is an error.
4. The row whose variant is the shipped config's (`configs/paper/<algo>_etr_<cell>.yaml` for
   on-policy runs, the `configs/peers/*.yaml` of that env for peers, the Table 1 config with
   the command's overrides for reproduce trials) goes into Table 1. Every other variant is
   shown as its own labelled row ("other configurations", with the keys that differ from the
   shipped config): never averaged with the shipped rows, never dropped silently.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covermarl.config_io import ConfigError, flatten, from_dict, to_dict
from covermarl.env.config import EnvConfig
from covermarl.errors import CovermarlError
from covermarl.paper.cells import setting_of
from covermarl.runs.aggregate import KEY_METRICS

METRICS: tuple[str, ...] = KEY_METRICS
"""Held-out metrics read from a summary when present (`coverage_pct` is required): the
aggregate tables' key metrics, one list."""

SUPERVISION: tuple[str, ...] = (
    "train.seed",
    "train.max_minutes",
    "train.torch_threads",
    "train.device",
    "train.eval_every",
    "train.eval_episodes",
    "train.eval_seed",
    "train.checkpoint_every",
    "train.log_every",
    "train.save_replay",
    "ppo.seed",
    "ppo.torch_threads",
    "ppo.eval_episodes",
    "ppo.eval_seed",
    "seed",
)
"""Config keys outside a summary's variant (plus the whole `eval` section, checked apart).

Why each is out: the seed is the axis rows aggregate over; a wall-clock cap depends on the
load of a shared machine (the CPU budget `train.max_cpu_minutes` and the env-step schedule
stay in); threads and device change speed, not the algorithm; the progress checks pick
`best.pt` but learn nothing (the on-policy loop's `eval_every` changed unit from rollouts to
episodes, so older summaries say 10 where today's YAML says 900). Rows list these keys where
their runs differ from the shipped config."""

METHOD_LABELS: dict[str, str] = {
    "mappo": "MAPPO (ETR)",
    "ippo": "IPPO (ETR)",
    "peer": "MaskablePPO peer (sb3-contrib)",
}
"""Row names of the summary-only methods (reproduce trials keep Table 1's names)."""

TRIAL_SCHEMA = "covermarl/table1-trial"
PLANNER_SCHEMA = "covermarl/table1-planner"
SCHEMA_VERSION = 1
"""Schema tags of the summaries `covermarl reproduce table1` exports."""

_HELDOUT = re.compile(r"^(?P<stem>.+)_heldout_seed(?P<seed>\d+)$")


class SummaryError(CovermarlError, ValueError):
    """A run summary is malformed (the message names the file and the field), or two
    summaries claim the same seed of one row."""

    exit_status = 2


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Metric:
    """One held-out metric of one run: mean and 95% interval over its episodes."""

    mean: float | None
    """Mean over the episodes that measured it (None: none did, e.g. never reached 100%)."""
    low: float | None
    """Lower bound of the interval (None when unknown)."""
    high: float | None
    """Upper bound of the interval (None when unknown)."""
    n: int
    """Episodes that measured it."""
    censored: int = 0
    """Episodes that could not (a makespan never reached)."""


@dataclass(frozen=True)
class RunSummary:
    """One run's summary, validated: what a Table 1 row needs."""

    path: Path
    """The file (for a peer: the training summary; `eval_path` is the evaluation's)."""
    source: str
    """Its schema: `on_policy`, `peer`, `trial` (a reproduce trial) or `planner`."""
    method: str
    """Row key: `mappo`, `ippo`, `peer`, a Table 1 config name, or `planner:<name>`."""
    config_name: str
    """Name of the config it ran (file stem of its YAML, or the planner's name)."""
    env: EnvConfig
    """Its environment."""
    seed: int
    """Training seed (planners: their own seed)."""
    config: Mapping[str, Any]
    """Its config, flattened (`section.key` -> value), defaults filled in."""
    eval_seed: int
    """Base seed of the held-out maps it was evaluated on."""
    eval_episodes: int
    """Held-out episodes."""
    greedy: Mapping[str, Metric]
    """Metrics of the greedy (masked argmax) policy, or of a planner."""
    sampled: Mapping[str, Metric] | None
    """Metrics of the sampled policy (None: not evaluated)."""
    train_seconds: float | None = None
    """Wall seconds of training (None: not recorded)."""
    eval_path: Path | None = None
    """A separate held-out evaluation file, when the coverage comes from one."""

    @property
    def setting(self) -> str:
        """Its Table 1 cell."""
        return setting_of(self.env)

    @property
    def variant(self) -> dict[str, Any]:
        """The config without `SUPERVISION` keys and the `eval` section."""
        return variant_of(self.config)

    @property
    def digest(self) -> str:
        """10 hex digits of a hash of `variant` (with its method)."""
        return digest_of(self.method, self.variant)

    @property
    def files(self) -> str:
        """Its file(s), for listings."""
        shown = display_path(self.path)
        return shown + (f" + {display_path(self.eval_path)}" if self.eval_path else "")


def display_path(path: str | Path) -> str:
    """`path` relative to the working directory when it is below it, else as given."""
    rel = os.path.relpath(path)
    return str(path) if rel.startswith("..") else rel


def variant_of(config: Mapping[str, Any]) -> dict[str, Any]:
    """`config` (flattened) without the keys of `SUPERVISION` and the `eval.` section."""
    return {
        k: canon(v) for k, v in config.items() if k not in SUPERVISION and not k.startswith("eval.")
    }


def digest_of(method: str, variant: Mapping[str, Any]) -> str:
    """Stable short hash of a method's variant."""
    text = json.dumps([method, sorted(variant.items())], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def canon(value: Any) -> Any:
    """Numbers as floats (15 == 15.0), tuples as lists: equal configs compare equal."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, list | tuple):
        return [canon(v) for v in value]
    return value


# --------------------------------------------------------------------------- schema


def _fail(path: Path, where: str, msg: str) -> SummaryError:
    return SummaryError(f"run summary {path}: field {where!r}: {msg}")


def _get(path: Path, obj: Mapping[str, Any], key: str, kind: str, where: str = "") -> Any:
    """obj[key] checked to be `kind` (int, number, str, bool, dict, list, + `|null`)."""
    name = f"{where}.{key}" if where else key
    if key not in obj:
        if kind.endswith("|null"):
            return None
        raise _fail(path, name, "missing")
    value = obj[key]
    base = kind.removesuffix("|null")
    if value is None and kind.endswith("|null"):
        return None
    ok = {
        "int": isinstance(value, int) and not isinstance(value, bool),
        "number": isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value),
        "str": isinstance(value, str),
        "bool": isinstance(value, bool),
        "dict": isinstance(value, dict),
        "list": isinstance(value, list),
    }[base]
    if not ok:
        raise _fail(path, name, f"expected {base}, got {value!r}"[:200])
    return value


def _number_or_null(path: Path, value: Any, where: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(path, where, f"expected a number or null, got {value!r}")
    return float(value)


def _metric(path: Path, obj: Any, where: str) -> Metric:
    """`{"mean", "ci95": [low, high], "n", "censored"?}` -> Metric."""
    if not isinstance(obj, dict):
        raise _fail(path, where, f"expected an object with mean/ci95/n, got {obj!r}"[:200])
    ci = _get(path, obj, "ci95", "list", where)
    if len(ci) != 2:
        raise _fail(path, f"{where}.ci95", f"expected [low, high], got {ci!r}")
    return Metric(
        mean=_number_or_null(path, obj.get("mean"), f"{where}.mean"),
        low=_number_or_null(path, ci[0], f"{where}.ci95"),
        high=_number_or_null(path, ci[1], f"{where}.ci95"),
        n=_get(path, obj, "n", "int", where),
        censored=_get(path, obj, "censored", "int|null", where) or 0,
    )


def _metrics(path: Path, obj: Any, where: str) -> dict[str, Metric]:
    """The METRICS present in a summary object; `coverage_pct` must be there with a mean."""
    if not isinstance(obj, dict):
        raise _fail(path, where, f"expected an object of metrics, got {obj!r}"[:200])
    if "coverage_pct" not in obj:
        raise _fail(path, f"{where}.coverage_pct", "missing")
    out = {k: _metric(path, obj[k], f"{where}.{k}") for k in METRICS if k in obj}
    if out["coverage_pct"].mean is None:
        raise _fail(path, f"{where}.coverage_pct.mean", "missing (null)")
    return out


def _experiment_config(path: Path, data: Any) -> Any:
    from covermarl.training.config import ExperimentConfig

    if not isinstance(data, dict):
        raise _fail(path, "config", "expected an object")
    try:
        return ExperimentConfig.from_dict(data)
    except ConfigError as err:
        raise _fail(path, "config", f"not a valid config today: {err}") from err


def _eval_section(path: Path, obj: Mapping[str, Any]) -> tuple[int, int]:
    ev = _get(path, obj, "eval", "dict")
    return _get(path, ev, "seed", "int", "eval"), _get(path, ev, "episodes", "int", "eval")


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SummaryError(f"run summary {path}: not readable JSON: {err}") from err
    if not isinstance(data, dict):
        raise SummaryError(f"run summary {path}: the top level must be an object")
    return data


def load_on_policy_summary(path: str | Path) -> RunSummary:
    """An on-policy run summary (`results/ppo/*.json`)."""
    p = Path(path)
    obj = _read_json(p)
    algo = _get(p, obj, "algo", "str")
    if algo not in ("mappo", "ippo"):
        raise _fail(p, "algo", f"expected 'mappo' or 'ippo', got {algo!r}")
    cfg = _experiment_config(p, obj.get("config"))
    if cfg.algo.name != algo:
        raise _fail(p, "algo", f"{algo!r} but config.algo.name is {cfg.algo.name!r}")
    seed = _get(p, obj, "seed", "int")
    if seed != cfg.train.seed:
        raise _fail(p, "seed", f"{seed} but config.train.seed is {cfg.train.seed}")
    eval_seed, episodes = _eval_section(p, obj)
    greedy = _metrics(p, obj.get("greedy"), "greedy")
    sampled = _metrics(p, obj.get("sampled"), "sampled")
    for name, m in (("greedy", greedy), ("sampled", sampled)):
        if m["coverage_pct"].n != episodes:
            raise _fail(p, f"{name}.coverage_pct.n", f"{m['coverage_pct'].n} != eval.episodes")
    _get(p, obj, "stopped_early", "bool|null")
    config_file = _get(p, obj, "config_file", "str|null")
    return RunSummary(
        path=p,
        source="on_policy",
        method=algo,
        config_name=Path(config_file).stem if config_file else f"{algo}_etr_{setting_of(cfg.env)}",
        env=cfg.env,
        seed=seed,
        config=flatten(cfg.to_dict()),
        eval_seed=eval_seed,
        eval_episodes=episodes,
        greedy=greedy,
        sampled=sampled,
        train_seconds=float(_get(p, obj, "train_seconds", "number")),
    )


def _peer_config(path: Path, data: Any) -> Any:
    from covermarl.training.peer_sb3 import PeerConfig

    if not isinstance(data, dict):
        raise _fail(path, "config", "expected an object")
    try:
        return from_dict(PeerConfig, data, where="config")
    except ConfigError as err:
        raise _fail(path, "config", f"not a valid peer config today: {err}") from err


def _peer_own_eval(path: Path, obj: Mapping[str, Any], variant: str) -> tuple[Metric, int, int]:
    """A peer summary's own `eval.<variant>` entry: coverage metric, eval seed, episodes."""
    where = f"eval.{variant}"
    ev = _get(path, _get(path, obj, "eval", "dict"), variant, "dict", "eval")
    episodes = _get(path, ev, "episodes", "int", where)
    ci = _get(path, ev, "coverage_pct_ci95", "list", where)
    if len(ci) != 2:
        raise _fail(path, f"{where}.coverage_pct_ci95", f"expected [low, high], got {ci!r}")
    metric = Metric(
        mean=float(_get(path, ev, "coverage_pct", "number", where)),
        low=_number_or_null(path, ci[0], f"{where}.coverage_pct_ci95"),
        high=_number_or_null(path, ci[1], f"{where}.coverage_pct_ci95"),
        n=episodes,
    )
    # summaries written before `ppo.eval_seed` existed were evaluated on base seed 0
    seed = _get(path, ev, "seed", "int|null", where)
    return metric, 0 if seed is None else seed, episodes


def load_peer_summaries(path: str | Path, heldout: Sequence[str | Path] = ()) -> list[RunSummary]:
    """A peer training summary as runs: one on its own evaluation, one per held-out file."""
    p = Path(path)
    obj = _read_json(p)
    _get(p, obj, "peer", "str")
    cfg = _peer_config(p, obj.get("config"))
    seed = _get(p, obj, "seed", "int")
    if seed != cfg.ppo.seed:
        raise _fail(p, "seed", f"{seed} but config.ppo.seed is {cfg.ppo.seed}")
    model = _get(p, obj, "model", "str").split(" (")[0]  # "run/model.zip (not committed)"
    seconds = float(_get(p, obj, "train_seconds", "number"))
    _get(p, obj, "agent_steps", "int")
    base = {
        "path": p,
        "source": "peer",
        "method": "peer",
        "config_name": cfg_name(obj, p),
        "env": cfg.env,
        "seed": seed,
        "config": flatten(to_dict(cfg)),
        "train_seconds": seconds,
    }
    g, g_seed, g_eps = _peer_own_eval(p, obj, "greedy")
    s, s_seed, s_eps = _peer_own_eval(p, obj, "sampled")
    if (g_seed, g_eps) != (s_seed, s_eps):
        raise _fail(p, "eval", "greedy and sampled were evaluated on different maps")
    runs = [
        RunSummary(
            **base,
            eval_seed=g_seed,
            eval_episodes=g_eps,
            greedy={"coverage_pct": g},
            sampled={"coverage_pct": s},
        )
    ]
    for h in map(Path, heldout):
        ev = _read_json(h)
        eval_seed = _get(h, ev, "eval_seed", "int")
        episodes = _get(h, ev, "episodes", "int")
        policies = _get(h, ev, "policies", "dict")
        key = f"sb3:{model}"
        if key not in policies:
            raise _fail(h, f"policies.{key}", f"missing (the model of {p})")
        greedy = _metrics(h, policies[key], f"policies.{key}")
        sampled = None
        if f"{key}:sampled" in policies:
            sampled = _metrics(h, policies[f"{key}:sampled"], f"policies.{key}:sampled")
        runs.append(
            RunSummary(
                **base,
                eval_seed=eval_seed,
                eval_episodes=episodes,
                greedy=greedy,
                sampled=sampled,
                eval_path=h,
            )
        )
    return runs


def cfg_name(obj: Mapping[str, Any], path: Path) -> str:
    """The config file stem named by a summary's `--config` command, else the file stem."""
    m = re.search(r"--config\s+(\S+)", str(obj.get("command", "")))
    return Path(m.group(1)).stem if m else path.stem


def _check_header(p: Path, obj: dict[str, Any], schema: str) -> None:
    """`obj` names `schema` and this module's `SCHEMA_VERSION`, else `SummaryError`."""
    if _get(p, obj, "schema", "str") != schema:
        raise _fail(p, "schema", f"expected {schema!r}, got {obj['schema']!r}")
    if _get(p, obj, "version", "int") != SCHEMA_VERSION:
        raise _fail(p, "version", f"expected {SCHEMA_VERSION}, got {obj['version']}")


def load_trial_summary(path: str | Path) -> RunSummary:
    """A reproduce trial's summary (`results/table1/*.json`, see `trial_summary`)."""
    p = Path(path)
    obj = _read_json(p)
    _check_header(p, obj, TRIAL_SCHEMA)
    name = _get(p, obj, "config_name", "str")
    cfg = _experiment_config(p, obj.get("config"))
    seed = _get(p, obj, "seed", "int")
    if seed != cfg.train.seed:
        raise _fail(p, "seed", f"{seed} but config.train.seed is {cfg.train.seed}")
    eval_seed, episodes = _eval_section(p, obj)
    sampled = obj.get("sampled")
    return RunSummary(
        path=p,
        source="trial",
        method=name,
        config_name=name,
        env=cfg.env,
        seed=seed,
        config=flatten(cfg.to_dict()),
        eval_seed=eval_seed,
        eval_episodes=episodes,
        greedy=_metrics(p, obj.get("greedy"), "greedy"),
        sampled=None if sampled is None else _metrics(p, sampled, "sampled"),
        train_seconds=_get(p, obj, "train_seconds", "number|null"),
    )


def load_planner_summary(path: str | Path) -> RunSummary:
    """A reproduce planner trial's summary (`results/table1/planners/*.json`)."""
    p = Path(path)
    obj = _read_json(p)
    _check_header(p, obj, PLANNER_SCHEMA)
    planner = _get(p, obj, "planner", "str")
    try:
        env = EnvConfig.from_dict(_get(p, obj, "env", "dict"))
    except ConfigError as err:
        raise _fail(p, "env", f"not a valid env config today: {err}") from err
    eval_seed, episodes = _eval_section(p, obj)
    return RunSummary(
        path=p,
        source="planner",
        method=f"planner:{planner}",
        config_name=planner,
        env=env,
        seed=_get(p, obj, "seed", "int"),
        config=flatten({"planner": planner, "env": to_dict(env)}),
        eval_seed=eval_seed,
        eval_episodes=episodes,
        greedy=_metrics(p, obj.get("greedy"), "greedy"),
        sampled=None,
        train_seconds=_get(p, obj, "seconds", "number|null"),
    )


def trial_summary(
    config: Any,
    config_name: str,
    family: str,
    result: Mapping[str, Any],
    overrides: Sequence[str],
    eval_seed: int,
    eval_episodes: int,
) -> dict[str, Any]:
    """The exported summary of one reproduce trial (schema `TRIAL_SCHEMA`).

    config: its resolved `ExperimentConfig`; result: the trial's result (`summary`,
    `summary_sampled`, `trial_wall_s`, `episodes`).
    """
    return {
        "schema": TRIAL_SCHEMA,
        "version": SCHEMA_VERSION,
        "config_name": config_name,
        "family": family,
        "config": config.to_dict(),
        "seed": config.train.seed,
        "overrides": list(overrides),
        "eval": {"seed": eval_seed, "episodes": eval_episodes},
        "greedy": dict(result["summary"]),
        "sampled": dict(result["summary_sampled"]) if "summary_sampled" in result else None,
        "train_seconds": result.get("trial_wall_s"),
        "episodes": result.get("episodes"),
    }


def planner_summary(
    planner: str, env: EnvConfig, seed: int, result: Mapping[str, Any], eval_seed: int, n: int
) -> dict[str, Any]:
    """The exported summary of one planner trial (schema `PLANNER_SCHEMA`)."""
    return {
        "schema": PLANNER_SCHEMA,
        "version": SCHEMA_VERSION,
        "planner": planner,
        "env": to_dict(env),
        "seed": seed,
        "eval": {"seed": eval_seed, "episodes": n},
        "greedy": dict(result["summary"]),
        "seconds": result.get("trial_wall_s"),
    }


def load_results(results_dir: str | Path, table1: bool = False) -> list[RunSummary]:
    """Every summary of a results folder (see the module docstring); `table1`: also the
    reproduce trials and planners. Missing sub-folders are empty."""
    root = Path(results_dir)
    runs = [load_on_policy_summary(p) for p in sorted((root / "ppo").rglob("*.json"))]
    peers = sorted((root / "peers").glob("*.json"))
    heldout: dict[str, list[Path]] = {}
    for p in peers:
        m = _HELDOUT.match(p.stem)
        if m:
            heldout.setdefault(m["stem"], []).append(p)
    for stem, files in heldout.items():
        if not (root / "peers" / f"{stem}.json").is_file():
            raise SummaryError(
                f"run summary {files[0]}: held-out evaluation without its training summary "
                f"{root / 'peers' / (stem + '.json')}"
            )
    for p in peers:
        if not _HELDOUT.match(p.stem):
            runs += load_peer_summaries(p, heldout.get(p.stem, []))
    if table1:
        runs += [load_trial_summary(p) for p in sorted((root / "table1").glob("*.json"))]
        planners = sorted((root / "table1" / "planners").glob("*.json"))
        runs += [load_planner_summary(p) for p in planners]
    return runs
