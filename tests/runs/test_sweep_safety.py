"""Sweep safety (issue 15, item 5): trials keyed by their resolved config + seed, workers die
with the driver, run folders locked against a second writer."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from covermarl.runs import sweep as sweep_mod
from covermarl.runs.sweep import LOCK_FILE, SWEEP_LOCK, SweepError, Trial, run_sweep

TINY = """
env: {height: 5, width: 5, n_static_obstacles: 2, n_agents: 2, window: 3, max_steps: 8}
train: {episodes: 4, num_envs: 2}
"""


def echo_trial(config_path: str, seed: int, run_dir: str, overrides: tuple[str, ...]) -> dict:
    """Records the call; result = the overrides it got (no training)."""
    with open(Path(run_dir) / "calls.txt", "a") as fh:
        fh.write("call\n")
    return {"overrides": list(overrides), "seed": seed}


def sleepy_trial(config_path: str, seed: int, run_dir: str, overrides: tuple[str, ...]) -> dict:
    """Writes its pid, then sleeps far longer than any test."""
    (Path(run_dir) / "worker.pid").write_text(str(os.getpid()))
    time.sleep(300)
    return {}


def _cfg(tmp_path: Path) -> str:
    p = tmp_path / "tiny.yaml"
    p.write_text(TINY)
    return str(p)


def _calls(out: Path) -> int:
    return sum(len(p.read_text().splitlines()) for p in out.rglob("calls.txt"))


def test_changed_trial_is_refused_naming_the_keys(tmp_path: Path) -> None:
    cfg, out = _cfg(tmp_path), tmp_path / "sweep"
    run_sweep([cfg], [0], out, trial_fn=echo_trial, workers=1, progress=False)
    ident = json.loads((out / "tiny" / "seed_0" / "trial.json").read_text())
    assert ident["config"]["env"]["height"] == 5 and ident["config"]["train"]["seed"] == 0
    with pytest.raises(SweepError, match=r"tiny seed 0 .*env\.window: 3 -> 5"):
        run_sweep([cfg], [0], out, trial_fn=echo_trial, overrides=["env.window=5"], progress=False)
    Path(cfg).write_text(TINY.replace("n_agents: 2", "n_agents: 3"))  # an edited config
    with pytest.raises(SweepError, match=r"env\.n_agents: 2 -> 3"):
        run_sweep([cfg], [0], out, trial_fn=echo_trial, progress=False)
    assert _calls(out) == 1  # nothing ran, nothing was overwritten


def test_more_episodes_reruns_the_trial_not_the_cache(tmp_path: Path) -> None:
    cfg, out = _cfg(tmp_path), tmp_path / "sweep"
    run_sweep([cfg], [0], out, trial_fn=echo_trial, workers=1, progress=False)
    same = run_sweep([cfg], [0], out, trial_fn=echo_trial, workers=1, progress=False)
    assert same.count("cached") == 1
    more = run_sweep(
        [cfg], [0], out, trial_fn=echo_trial, overrides=["train.episodes=9"], progress=False
    )
    assert more.count("done") == 1 and more.record("tiny", 0)["result"]["overrides"] == [
        "train.episodes=9"
    ]
    assert _calls(out) == 2


def test_non_experiment_configs_are_keyed_by_file_and_overrides(tmp_path: Path) -> None:
    cfg = tmp_path / "toy.yaml"
    cfg.write_text("base: 1\n")
    out = tmp_path / "sweep"
    run_sweep([str(cfg)], [0], out, trial_fn=echo_trial, workers=1, progress=False)
    with pytest.raises(SweepError, match=r"overrides: \[\] -> \['bonus=1'\]"):
        run_sweep([str(cfg)], [0], out, trial_fn=echo_trial, overrides=["bonus=1"], progress=False)
    cfg.write_text("base: 2\n")
    with pytest.raises(SweepError, match="config_sha256"):
        run_sweep([str(cfg)], [0], out, trial_fn=echo_trial, progress=False)


def test_a_result_without_trial_json_is_refused(tmp_path: Path) -> None:
    cfg, out = _cfg(tmp_path), tmp_path / "sweep"
    (out / "tiny" / "seed_0").mkdir(parents=True)
    (out / "tiny" / "seed_0" / "result.json").write_text("{}")
    with pytest.raises(SweepError, match=r"no trial\.json says what it ran"):
        run_sweep([cfg], [0], out, trial_fn=echo_trial, progress=False)


def test_bad_config_is_refused_before_any_work(tmp_path: Path) -> None:
    cfg, out = _cfg(tmp_path), tmp_path / "sweep"
    with pytest.raises(SweepError, match=r"tiny seed 0: .*env\.lambda1 must be >= 0"):
        run_sweep([cfg], [0], out, overrides=["env.lambda1=-1"], progress=False)
    assert not (out / "tiny").exists()


def test_locked_trial_folder_and_sweep_folder_are_detected(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg, out = _cfg(tmp_path), tmp_path / "sweep"
    run_dir = out / "tiny" / "seed_0"
    monkeypatch.setattr(sweep_mod, "TRIAL_LOCK_WAIT_S", 0.3)
    trial = Trial(config_path=cfg, config="tiny", seed=0, run_dir=str(run_dir))
    with sweep_mod._locked(run_dir / LOCK_FILE, 0.0, "x"):
        rec = sweep_mod.execute_trial(echo_trial, trial)
    assert rec["status"] == "failed"
    assert f"in use by another process (pid {os.getpid()})" in rec["error"]
    assert sweep_mod.execute_trial(echo_trial, trial)["status"] == "done"  # lock released
    with (
        sweep_mod._locked(out / SWEEP_LOCK, 0.0, "x"),
        pytest.raises(SweepError, match=r"sweep folder .* in use by another process"),
    ):
        run_sweep([cfg], [1], out, trial_fn=echo_trial, progress=False)


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"  # a zombie has exited (nobody reaped it yet)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_a_killed_driver(tmp_path: Path) -> None:
    cfg, out = _cfg(tmp_path), tmp_path / "sweep"
    here = Path(__file__).parent
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "import test_sweep_safety as t;"
        "from covermarl.runs.sweep import run_sweep;"
        "run_sweep([sys.argv[2]], [0], sys.argv[3], trial_fn=t.sleepy_trial, workers=1,"
        " progress=False)"
    )
    driver = subprocess.Popen([sys.executable, "-c", script, str(here), cfg, str(out)])
    pid_file = out / "tiny" / "seed_0" / "worker.pid"
    try:
        deadline = time.monotonic() + 120
        while not pid_file.is_file() or not pid_file.read_text():
            assert driver.poll() is None, "the driver exited early"
            assert time.monotonic() < deadline, "the worker never started"
            time.sleep(0.2)
        worker = int(pid_file.read_text())
        assert _alive(worker)
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        deadline = time.monotonic() + 10
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker), "the worker outlived its driver"
    finally:
        if driver.poll() is None:
            driver.kill()
