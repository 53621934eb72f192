"""The Ray backend of ``ncbf-gym benchmark`` and ``ncbf-gym train --seeds N``: the --quick
grid on a local 2-CPU Ray instance equals the local backend row for row; an injected fault
(an exception or a dead worker) is retried; a permanent one is reported with every other
row kept; multi-seed training writes one run per seed; the local backend never imports
Ray; without Ray, --backend ray says what to install."""

from __future__ import annotations

import csv
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
import ray  # the test extra installs it: a missing Ray fails here, it is not skipped
import yaml

import ncbf_gym.experiments.benchmark as benchmark
import ncbf_gym.experiments.benchmark.run as benchmark_run
from ncbf_gym import ConfigError
from ncbf_gym.cli import EXIT_FAILED_TASKS, main
from ncbf_gym.experiments.config import config_path
from ncbf_gym.registration import ACC_ID

# A small grid for the fault tests: 2 agents x 2 filters x 2 scenarios x 2 seeds.
SMALL = ["--quick", "--agents", "idm", "random", "--filters", "none", "ncbf"]
SMALL += ["--scenarios", "paper", "brake", "--seeds", "2"]
TARGET = ("random", "ncbf", "brake", 1)  # the (agent, filter, scenario, seed) that fails


@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray instance with this machine's 2 CPUs for the whole module."""
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
    )
    yield ray.cluster_resources()
    ray.shutdown()


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _key(row: dict[str, str]) -> tuple[str, str, str, int]:
    return (row["agent"], row["filter"], row["scenario"], int(row["seed"]))


def _flaky(log_dir: Path, failures: int, mode: str = "raise"):
    """A stand-in for ``benchmark.run._run_task`` whose TARGET task fails its first ``failures``
    attempts (raises, or kills its worker process); every attempt leaves a file in
    ``log_dir``. A closure, so Ray pickles it by value and ships it to the workers."""

    def task(args):
        cell, seed = args
        key = (cell.agent, cell.filter, cell.scenario, seed)
        name = "-".join(map(str, key))
        attempt = len(list(log_dir.glob(f"{name}.*")))
        (log_dir / f"{name}.{attempt}.{os.getpid()}").touch()
        if key == TARGET and attempt < failures:
            if mode == "crash":
                os._exit(1)  # the worker dies mid-task
            raise RuntimeError(f"injected fault in {name}, attempt {attempt + 1}")
        return benchmark.run_cell(cell, seed)

    return task


def _attempts(log_dir: Path) -> dict[tuple[str, ...], int]:
    counts: dict[tuple[str, ...], int] = {}
    for p in log_dir.iterdir():
        key = tuple(p.name.split(".")[0].split("-"))
        counts[key] = counts.get(key, 0) + 1
    return counts


@pytest.fixture(scope="module")
def small_local(tmp_path_factory):
    """The small grid on the local backend, in this process: the reference rows."""
    out = tmp_path_factory.mktemp("small_local")
    assert main(["-q", "benchmark", *SMALL, "--workers", "1", "--out", str(out)]) == 0
    return out


# ---------------------------------------------------------------------- no Ray needed
def test_local_backend_never_imports_ray(tmp_path):
    code = (
        "import sys\n"
        "from ncbf_gym.cli import main\n"
        "argv = ['-q', 'benchmark', '--quick', '--agents', 'idm', '--filters', 'ncbf',\n"
        "        '--scenarios', 'paper', '--seeds', '1', '--workers', '1', '--out', sys.argv[1]]\n"
        "assert main(argv) == 0\n"
        "assert main(['-q', 'train', '--help']) == 0\n"
        "import ncbf_gym.experiments.training, ncbf_gym.experiments.distributed\n"
        "print(sorted(m for m in sys.modules if m == 'ray' or m.startswith('ray.')))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
    assert len(_rows(tmp_path / "episodes.csv")) == 1


def test_ray_backend_without_ray_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    config = benchmark.load_benchmark_config(quick=True).select(agents=["idm"], seeds=1)
    hint = r'--backend ray needs Ray.*pip install "ncbf-gym\[ray\]"'
    with pytest.raises(ConfigError, match=hint):
        benchmark.run_benchmark(config, tmp_path / "api", backend="ray", plots=False)
    out = tmp_path / "cli"
    assert main(["benchmark", *SMALL, "--backend", "ray", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert 'pip install "ncbf-gym[ray]"' in err and "--backend local" in err
    assert not (out / "episodes.csv").exists()
    argv = ["train", "--seeds", "2", "--backend", "ray", "--out", str(tmp_path / "t")]
    assert main(argv) == 2
    assert 'pip install "ncbf-gym[ray]"' in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["benchmark", "--address", "auto"], r"--address 'auto' is only used with --backend ray"),
        (["train", "--address", "auto"], r"--address 'auto' is only used with --backend ray"),
        (["benchmark", "--backend", "ray", "--address", " "], r"--address ' ' is invalid"),
    ],
)
def test_bad_backend_arguments(tmp_path, capsys, argv, match):
    import re

    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not (tmp_path / "episodes.csv").exists()


def test_unknown_backend_lists_the_valid_ones(tmp_path, capsys):
    config = benchmark.load_benchmark_config(quick=True).select(agents=["idm"], seeds=1)
    with pytest.raises(ConfigError, match=r"unknown backend 'dask'.*\['local', 'ray'\]"):
        benchmark.run_grid(config, backend="dask")
    assert main(["benchmark", "--backend", "dask", "--out", str(tmp_path)]) == 2
    assert "invalid choice: 'dask'" in capsys.readouterr().err


# ---------------------------------------------------------------------- on Ray
@pytest.mark.slow
def test_quick_grid_on_ray_equals_the_local_backend(ray_cluster, tmp_path, capsys):
    assert ray_cluster["CPU"] == 2
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert main(["-q", "benchmark", "--quick", "--out", str(local)]) == 0  # 2 processes
    assert main(["-q", "benchmark", "--quick", "--backend", "ray", "--out", str(remote)]) == 0
    assert "backend ray" in capsys.readouterr().out
    # same seeds, same numbers, same order: the file is identical byte for byte
    text = (local / "episodes.csv").read_text()
    assert (remote / "episodes.csv").read_text() == text
    config = benchmark.load_benchmark_config(quick=True)
    rows = _rows(remote / "episodes.csv")
    grid = len(config.agents) * len(config.filters) * len(config.scenarios) * len(config.seeds)
    assert len(rows) == len(config.tasks()) == grid
    assert [_key(r) for r in rows] == [
        (c.agent, c.filter, c.scenario, s) for c, s in config.tasks()
    ]
    # the same files, the same timing keys, the same report apart from the wall times
    assert {p.name for p in remote.iterdir()} == {p.name for p in local.iterdir()}
    assert [_key(r) for r in _rows(remote / "timing.csv")] == [_key(r) for r in rows]
    a = json.loads((local / "summary.json").read_text())
    b = json.loads((remote / "summary.json").read_text())
    assert b["backend"]["name"] == "ray" and b["backend"]["cpus"] == 2
    assert a["backend"] == {"name": "local", "workers": 2}
    assert a["failures"] == b["failures"] == []
    assert a["collisions"] == b["collisions"] and a["checks"] == b["checks"]
    strip = ("mean_solve_time_us",)
    assert [{k: v for k, v in c.items() if k not in strip} for c in a["cells"]] == [
        {k: v for k, v in c.items() if k not in strip} for c in b["cells"]
    ]


@pytest.mark.parametrize("mode", ["raise", "crash"])
def test_a_failed_task_is_retried(ray_cluster, small_local, tmp_path, monkeypatch, mode):
    log_dir = tmp_path / "attempts"
    log_dir.mkdir()
    monkeypatch.setattr(benchmark_run, "_run_task", _flaky(log_dir, failures=1, mode=mode))
    config = benchmark.load_benchmark_config(quick=True).select(
        agents=["idm", "random"], filters=["none", "ncbf"], scenarios=["paper", "brake"], seeds=2
    )
    result = benchmark.run_benchmark(config, tmp_path / "out", backend="ray", plots=False)
    # the first attempt of TARGET failed, the retry succeeded, nothing else ran twice
    attempts = _attempts(log_dir)
    assert attempts.pop(tuple(map(str, TARGET))) == 2
    assert len(attempts) == 15 and set(attempts.values()) == {1}
    assert result.failures == [] and result.summary["failures"] == []
    assert (tmp_path / "out" / "episodes.csv").read_text() == (
        small_local / "episodes.csv"
    ).read_text()


def test_a_permanent_failure_is_reported_and_every_other_row_kept(
    ray_cluster, small_local, tmp_path, monkeypatch, capsys
):
    log_dir = tmp_path / "attempts"
    log_dir.mkdir()
    monkeypatch.setattr(benchmark_run, "_run_task", _flaky(log_dir, failures=10**6))
    out = tmp_path / "out"
    code = main(["benchmark", *SMALL, "--backend", "ray", "--out", str(out)])
    assert code == EXIT_FAILED_TASKS == 1
    stdout = capsys.readouterr().out
    assert "FAILED: 1 episode(s) failed on every attempt" in stdout
    assert "agent=random, filter=ncbf, scenario=brake, seed=1: RuntimeError: injected" in stdout
    # three attempts (max_retries = 2), then given up
    assert _attempts(log_dir)[tuple(map(str, TARGET))] == 3
    # every other row is there, identical to the local backend's, in grid order
    reference = _rows(small_local / "episodes.csv")
    rows = _rows(out / "episodes.csv")
    assert rows == [r for r in reference if _key(r) != TARGET]
    assert len(rows) == len(reference) - 1 == 15
    summary = json.loads((out / "summary.json").read_text())
    (failure,) = summary["failures"]
    assert failure["key"] == dict(zip(("agent", "filter", "scenario", "seed"), TARGET, strict=True))
    assert failure["error"] == "RuntimeError" and failure["attempts"] == 3
    assert failure["message"] == "injected fault in random-ncbf-brake-1, attempt 3"
    assert summary["collisions"]["ncbf"]["brake"]["episodes"] == 3  # 4 - the failed one
    md = (out / "summary.md").read_text()
    assert "## Failed tasks" in md
    assert "| random | ncbf | brake | 1 | RuntimeError: injected fault" in md


def _ppo_config(tmp_path: Path) -> Path:
    shipped = yaml.safe_load(config_path("ppo.yaml").read_text())[ACC_ID]
    block = {**shipped, "n_envs": 2, "n_steps": 256, "batch_size": 64, "n_epochs": 2}
    block.update(eval_episodes=1, eval_leads=["constant"], filter="ncbf")
    path = tmp_path / "ppo.yaml"
    path.write_text(yaml.safe_dump({ACC_ID: block}))
    return path


def test_multi_seed_training_on_ray_writes_one_run_per_seed(ray_cluster, tmp_path, capsys):
    from stable_baselines3 import PPO

    from ncbf_gym.experiments.training import load_ppo_config, train_seeds

    path = _ppo_config(tmp_path)
    out = tmp_path / "ray"
    argv = ["-q", "train", "--config", str(path), "--timesteps", "1024", "--seeds", "2"]
    assert main([*argv, "--backend", "ray", "--out", str(out)]) == 0
    assert "2/2 seeds" in capsys.readouterr().out
    summary = json.loads((out / "seeds_summary.json").read_text())
    assert summary["seeds"] == summary["trained"] == [0, 1] and summary["failures"] == []
    assert summary["backend"]["name"] == "ray"
    for seed in (0, 1):
        run = out / f"seed_{seed}"
        for name in ("model.zip", "config.yaml", "train_summary.json"):
            assert (run / name).is_file(), name
        assert list((run / "tb" / "ppo_1").glob("events.out.tfevents.*"))
        assert yaml.safe_load((run / "config.yaml").read_text())[ACC_ID]["seed"] == seed
        s = json.loads((run / "train_summary.json").read_text())
        assert s["timesteps"] == 1024 and s["collisions"] == 0

    # the same seeds on the local backend give the same runs (the same trained weights)
    local = train_seeds(load_ppo_config(path).replace(n_timesteps=1024), tmp_path / "local", 2)
    for seed in (0, 1):
        mine = json.loads((out / f"seed_{seed}" / "train_summary.json").read_text())
        theirs = local.runs[seed].summary
        drop = ("wall_time_s", "steps_per_s")
        assert {k: v for k, v in mine.items() if k not in drop} == {
            k: v for k, v in theirs.items() if k not in drop
        }
        a = PPO.load(out / f"seed_{seed}" / "model.zip", device="cpu").policy.state_dict()
        b = PPO.load(local.runs[seed].paths["model"], device="cpu").policy.state_dict()
        assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)
    # and the two seeds are two different runs
    a = PPO.load(out / "seed_0" / "model.zip", device="cpu").policy.state_dict()
    b = PPO.load(out / "seed_1" / "model.zip", device="cpu").policy.state_dict()
    assert any(not (a[k] == b[k]).all() for k in a)
