# ruff: noqa: E501  (the probe table reads best as one row per probe)
"""Command-line probes of issue 15 (item 7 and more): every bad argument or output path is one
line `covermarl X: error: ...` on stderr naming the option, exit status 2, before any work;
`--debug` / COVERMARL_DEBUG=1 show the traceback instead."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from covermarl.cli import main
from covermarl.config_io import ConfigError, configs_dir

DEFAULT = str(configs_dir() / "default.yaml")
EVAL = ["evaluate", "--preset", "paper-10x10", "--policy", "random", "--no-progress"]
RENDER = ["render", "--preset", "paper-10x10", "--policy", "random"]


def call(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Run the CLI in-process -> (exit status, stderr). argparse errors exit via SystemExit."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


def _paths(tmp: Path) -> dict[str, str]:
    folder = tmp / "folder.gif"
    folder.mkdir()
    afile = tmp / "afile"
    afile.write_text("x")
    return {
        "DIR": str(folder),
        "FILE": str(afile),
        "RO": "/proc/covermarl-test/out",
        "TMP": str(tmp),
    }


# (id, argv with DIR / FILE / RO / TMP placeholders, regex on stderr)
PROBES = [
    ("--set bad yaml", ["train", "--config", DEFAULT, "--set", "env.layout=[a, b"], r"covermarl train: error: override 'env\.layout=\[a, b'.*not valid YAML"),
    ("--set bad value", ["train", "--config", DEFAULT, "--set", "env.lambda1=-1", "--out", "TMP/r"], r"env\.lambda1 must be >= 0, got -1"),
    ("--set nan", ["bench", "train", "--config", DEFAULT, "--set", "env.reward_cover=.nan"], r"env\.reward_cover.*nan"),
    ("evaluate --episodes 0", [*EVAL, "--episodes", "0"], r"argument --episodes: must be >= 1, got 0"),
    ("evaluate --num-envs 0", [*EVAL, "--num-envs", "0"], r"argument --num-envs: must be >= 1, got 0"),
    ("evaluate --json dir", [*EVAL, "--json", "DIR"], r"--json .*folder\.gif is a folder"),
    ("evaluate --json read-only", [*EVAL, "--json", "RO/report.json"], r"--json .*cannot write into /proc"),
    ("evaluate --plots file", [*EVAL, "--plots", "FILE"], r"--plots .*afile is a file, not a folder"),
    ("evaluate --plots read-only", [*EVAL, "--plots", "RO"], r"--plots .*cannot write into /proc"),
    ("evaluate --device tpu9", [*EVAL, "--device", "tpu9"], r"argument --device: 'tpu9' is not a torch device"),
    ("evaluate bad policy", ["evaluate", "--preset", "paper-10x10", "--policy", "nosuch"], r"covermarl evaluate: error: .*nosuch"),
    ("evaluate bad preset", ["evaluate", "--preset", "nope", "--policy", "random"], r"unknown preset 'nope'"),
    ("render --fps 0", [*RENDER, "--out", "TMP/a.gif", "--fps", "0"], r"argument --fps: must be a finite number > 0, got 0"),
    ("render --out dir", [*RENDER, "--out", "DIR"], r"--out .*folder\.gif is a folder"),
    ("render --out read-only", [*RENDER, "--out", "RO/a.gif"], r"--out .*cannot write into /proc"),
    ("render --out .png", [*RENDER, "--out", "TMP/frame.png"], r"--out .*frame\.png: unsupported file type '\.png'; use \.gif"),
    ("bench train --updates 0", ["bench", "train", "--config", DEFAULT, "--updates", "0"], r"argument --updates: must be >= 1, got 0"),
    ("bench train --config nope", ["bench", "train", "--config", "nope.yaml"], r"--config nope\.yaml does not exist"),
    ("bench env --preset nope", ["bench", "env", "--preset", "nope"], r"covermarl bench env: error: unknown preset 'nope'"),
    ("bench env --num-envs 0", ["bench", "env", "--num-envs", "0"], r"argument --num-envs: must be >= 1"),
    ("bench replay --capacity 0", ["bench", "replay", "--capacity", "0"], r"argument --capacity: must be >= 1, got 0"),
    ("bench fuzz --seconds 0", ["bench", "fuzz", "--seconds", "0"], r"argument --seconds: must be a finite number > 0"),
    ("train --out file", ["train", "--config", DEFAULT, "--out", "FILE"], r"--out .*afile is a file, not a folder"),
    ("train --out read-only", ["train", "--config", DEFAULT, "--out", "RO"], r"--out .*cannot write into /proc"),
    ("train --episodes 0", ["train", "--config", DEFAULT, "--episodes", "0"], r"argument --episodes: must be >= 1"),
    ("train no config", ["train"], r"covermarl train: error: --config is required"),
    ("train --config nope", ["train", "--config", "nope.yaml"], r"--config nope\.yaml does not exist"),
    ("train --resume empty", ["train", "--resume", "TMP"], r"--resume .*: no last\.pt there"),
    ("sweep --out file", ["sweep", "--configs", DEFAULT, "--out", "FILE"], r"covermarl sweep: error: --out .*afile is a file"),
    ("sweep --out read-only", ["sweep", "--configs", DEFAULT, "--out", "RO"], r"--out .*cannot write into /proc"),
    ("sweep --workers 0", ["sweep", "--configs", DEFAULT, "--workers", "0"], r"argument --workers: must be >= 1"),
    ("sweep --configs nope", ["sweep", "--configs", "nope.yaml", "--out", "TMP/s"], r"--configs nope\.yaml does not exist"),
    ("demo --out file", ["demo", "--out", "FILE"], r"covermarl demo: error: --out .*afile is a file"),
    ("demo --out read-only", ["demo", "--out", "RO"], r"--out .*cannot write into /proc"),
    ("demo --episodes 0", ["demo", "--episodes", "0"], r"argument --episodes: must be >= 1"),
    ("reproduce --out file", ["reproduce", "table1", "--out", "FILE"], r"covermarl reproduce: error: --out .*afile is a file"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "message"), [p[1:] for p in PROBES], ids=[p[0] for p in PROBES])
def test_bad_argument_is_one_line_error_before_work(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = _paths(tmp_path)
    for key, value in paths.items():
        argv = [a.replace(key, value) if key in a else a for a in argv]
    t0 = time.perf_counter()
    code, err = call(argv, capsys)
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err
    assert any(__import__("re").search(message, line) for line in lines), err
    # no work was done: a few seconds at most (torch imports included) and nothing written
    assert time.perf_counter() - t0 < 30
    assert not (Path(paths["TMP"]) / "r").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through permission bits")
def test_read_only_file_and_folder_by_permissions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ro_file = tmp_path / "ro.json"
    ro_file.write_text("{}")
    ro_file.chmod(0o444)
    code, err = call([*EVAL, "--json", str(ro_file)], capsys)
    assert code == 2 and "is not writable" in err
    ro_dir = tmp_path / "ro"
    ro_dir.mkdir()
    ro_dir.chmod(0o555)
    code, err = call(["train", "--config", DEFAULT, "--out", str(ro_dir / "run")], capsys)
    assert code == 2 and "cannot write into" in err


def test_debug_flag_and_variable_show_the_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["train", "--config", DEFAULT, "--set", "env.layout=[a, b"]
    with pytest.raises(ConfigError, match="not valid YAML"):
        main([*argv, "--debug"])
    monkeypatch.setenv("COVERMARL_DEBUG", "1")
    with pytest.raises(ConfigError, match="not valid YAML"):
        main(argv)
    monkeypatch.setenv("COVERMARL_DEBUG", "0")
    assert call(argv, capsys)[0] == 2


def test_runtime_errors_exit_1(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A CovermarlError that is not a usage error (here a map that cannot be generated) is
    one line too, with exit status 1; a Ctrl-C outside training exits with 130."""
    from covermarl.env import bench
    from covermarl.env.maps import MapGenerationError

    def fail(*args: object, **kwargs: object) -> None:
        raise MapGenerationError("no connected 10x10 map\nin 200 tries")

    monkeypatch.setattr(bench, "bench_core", fail)
    code, err = call(["bench", "env", "--steps", "1"], capsys)
    assert code == 1
    assert err.strip() == "covermarl bench env: error: no connected 10x10 map | in 200 tries"

    def interrupt(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(bench, "bench_core", interrupt)
    code, err = call(["bench", "env", "--steps", "1"], capsys)
    assert code == 130 and err.strip() == "covermarl bench env: interrupted"
