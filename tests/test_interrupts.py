"""Interrupts and output folders of the ``ncbf-gym`` commands.

SIGINT and SIGTERM end ``benchmark`` (two local worker processes) and ``train`` with one
line on stderr and exit code 130 / 143, and what the run had written is gone; a second
run into a used ``--out`` is refused without ``--overwrite``, and with it the first run's
files are replaced, never mixed with the new ones.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from ncbf_gym.cli import MANIFEST, main
from ncbf_gym.experiments.config import config_path
from ncbf_gym.registration import ACC_ID

ROOT = Path(__file__).resolve().parents[1]


def _start(argv: list[str], err: Path) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "ncbf_gym.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=err.open("w"),
        env=env,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


def _interrupt(proc: subprocess.Popen, err: Path, started: str, sig: int) -> tuple[int, str]:
    """Wait for ``started`` on stderr, send ``sig`` (SIGINT to the process group, as
    Ctrl-C does; SIGTERM to the process, as ``kill`` does); the exit code and what stderr
    got after the signal."""
    deadline = time.monotonic() + 60
    while started not in err.read_text():
        assert proc.poll() is None, err.read_text()
        assert time.monotonic() < deadline, "the command did not start"
        time.sleep(0.05)
    time.sleep(1.0)  # into the work
    before = len(err.read_text())
    assert proc.poll() is None, "finished before the signal: give it more work"
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        code = proc.wait(timeout=90)
    except subprocess.TimeoutExpired:  # say what it printed, and leave no process behind
        ps = subprocess.run(["ps", "-o", "pid,stat,etime,args", "-g", str(proc.pid)],
                            capture_output=True, text=True).stdout  # fmt: skip
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        pytest.fail(f"no exit within 90 s of the signal; stderr: {err.read_text()!r}; ps: {ps}")
    return code, err.read_text()[before:]


SIGNALS = [(signal.SIGINT, 130), (signal.SIGTERM, 143)]
"""The two signals and their exit codes; each command runs one of them in the quick suite
and the other with the slow tests."""


def _signals(quick: int) -> list[Any]:
    return [
        case if i == quick else pytest.param(*case, marks=pytest.mark.slow)
        for i, case in enumerate(SIGNALS)
    ]


@pytest.mark.parametrize(("sig", "code"), _signals(quick=0))
def test_benchmark_interrupted_leaves_nothing(tmp_path, sig, code):
    out = tmp_path / "bench"
    argv = ["benchmark", "--quick", "--seeds", "20", "--workers", "2", "--out", str(out)]
    proc = _start(argv, tmp_path / "err")
    got, err = _interrupt(proc, tmp_path / "err", "benchmark: ", sig)
    lines = [line for line in err.splitlines() if line.strip()]
    assert got == code
    assert lines == [f"ncbf-gym benchmark: interrupted; nothing written to {out}"], err
    assert proc.stdout.read() == b""
    assert not out.exists()  # it created the folder, so the folder is gone too
    assert _alive_in_group(proc.pid) == []  # no worker outlives the run


def _alive_in_group(pgid: int) -> list[str]:
    """The processes of group ``pgid`` that still run, after up to 5 s (multiprocessing's
    resource tracker ends when it sees its parent gone)."""
    deadline = time.monotonic() + 5
    while True:
        ps = subprocess.run(
            ["ps", "-o", "stat=,args=", "-g", str(pgid)], capture_output=True, text=True
        )
        alive = [line for line in ps.stdout.splitlines() if not line.lstrip().startswith("Z")]
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


def _ppo_config(tmp_path: Path) -> Path:
    shipped = yaml.safe_load(config_path("ppo.yaml").read_text())
    block = {**shipped[ACC_ID], "n_envs": 2, "n_steps": 256, "batch_size": 64, "n_epochs": 2}
    path = tmp_path / "ppo.yaml"
    path.write_text(yaml.safe_dump({ACC_ID: block}))
    return path


@pytest.mark.parametrize(("sig", "code"), _signals(quick=1))
def test_train_interrupted_leaves_nothing(tmp_path, sig, code):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "used"
    out.mkdir()  # a folder that existed before the run stays, empty
    argv = ["train", "--config", str(_ppo_config(tmp_path)), "--filter", "none"]
    argv += ["--timesteps", "200000", "--out", str(out)]
    proc = _start(argv, tmp_path / "err")
    got, err = _interrupt(proc, tmp_path / "err", "training PPO on", sig)
    lines = [line for line in err.splitlines() if line.strip()]
    assert got == code
    assert lines == [f"ncbf-gym train: interrupted; nothing written to {out}"], err
    assert out.is_dir() and list(out.iterdir()) == []  # no config.yaml or tb/ without a model


SMALL = ["--v0s", "20", "--steps", "50"]


def _listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def test_a_used_folder_is_refused_then_overwritten(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["-q", "conservatism", "--out", str(out), *SMALL]) == 0
    first = _listing(out)
    manifest = json.loads(first[MANIFEST])
    assert manifest["command"] == "conservatism"
    assert manifest["files"] == sorted(set(first) - {MANIFEST})
    (out / "conservatism.png").rename(out / "stale.png")  # as a file of another grid
    manifest["files"] = sorted({*manifest["files"], "stale.png"} - {"conservatism.png"})
    (out / MANIFEST).write_text(json.dumps(manifest))
    before = _listing(out)
    capsys.readouterr()

    assert main(["-q", "conservatism", "--out", str(out), *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(out) in err and "--overwrite" in err, err
    assert "conservatism" in err
    assert _listing(out) == before  # nothing changed

    assert main(["-q", "conservatism", "--overwrite", "--out", str(out), *SMALL]) == 0
    after = _listing(out)
    assert "stale.png" not in after and "conservatism.png" in after
    assert json.loads(after[MANIFEST])["files"] == sorted(set(after) - {MANIFEST})


def test_another_commands_folder_and_foreign_files(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["-q", "conservatism", "--out", str(out), *SMALL]) == 0
    capsys.readouterr()
    argv = ["-q", "benchmark", "--quick", "--out", str(out)]
    assert main(argv) == 2  # refused before any work
    err = capsys.readouterr().err.strip()
    assert "'ncbf-gym conservatism' run" in err and "--overwrite" in err and str(out) in err
    (out / "notes.txt").write_text("mine")
    before = _listing(out)
    assert main(["-q", "conservatism", "--overwrite", "--out", str(out), *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "notes.txt" in err and str(out) in err, err
    assert _listing(out) == before  # --overwrite never deletes a file no run listed


def test_a_folder_without_manifest_is_refused(tmp_path, capsys):
    (tmp_path / "old.csv").write_text("x")
    assert main(["-q", "conservatism", "--out", str(tmp_path), *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert "no ncbf-gym run wrote it" in err and str(tmp_path) in err and err.count("\n") == 0
    argv = ["-q", "conservatism", "--overwrite", "--out", str(tmp_path), *SMALL]
    assert main(argv) == 2  # not even with --overwrite
    assert "no ncbf-gym run wrote it" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["old.csv"]


def test_a_manifest_cannot_delete_outside_its_folder(tmp_path, capsys):
    out, outside = tmp_path / "o", tmp_path / "keep.txt"
    outside.write_text("mine")
    assert main(["-q", "conservatism", "--out", str(out), *SMALL]) == 0
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["files"].append("../keep.txt")
    (out / MANIFEST).write_text(json.dumps(manifest))
    assert main(["-q", "conservatism", "--overwrite", "--out", str(out), *SMALL]) == 0
    assert outside.read_text() == "mine"


def test_an_error_mid_run_leaves_nothing(tmp_path, monkeypatch, capsys):
    from ncbf_gym.errors import InputError
    from ncbf_gym.experiments import conservatism

    def fails(result, out, command):
        (Path(out) / "conservatism.json").write_text("{")  # half written
        raise InputError("disk full")

    monkeypatch.setattr(conservatism, "write_conservatism", fails)
    out = tmp_path / "o"
    assert main(["-q", "conservatism", "--out", str(out), *SMALL]) == 2
    assert "disk full" in capsys.readouterr().err
    assert not out.exists()


def test_benchmark_overwrite_drops_the_earlier_grids_pictures(tmp_path, capsys):
    out = tmp_path / "b"
    small = ["-q", "benchmark", "--quick", "--agents", "idm", "--filters", "none", "--seeds", "1"]
    assert main([*small, "--scenarios", "paper", "brake", "--out", str(out)]) == 0
    assert (out / "traces_brake.png").exists()
    assert main([*small, "--scenarios", "paper", "--out", str(out)]) == 2
    assert (out / "traces_brake.png").exists()  # refused: nothing changed
    assert main([*small, "--scenarios", "paper", "--overwrite", "--out", str(out)]) == 0
    present = sorted(p.name for p in out.iterdir())
    assert "traces_brake.png" not in present and "traces_paper.png" in present
    assert json.loads((out / MANIFEST).read_text())["files"] == sorted(set(present) - {MANIFEST})
