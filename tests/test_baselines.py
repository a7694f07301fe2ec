"""The benchmark, figure and speed scripts: smoke tests by subprocess with tiny budgets, and the metrics."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

from baselines.evaluate import rollout
from baselines.metrics import _recovery_time, episode_metrics
from baselines.paper import FIGURES, figures


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, cwd=cwd, timeout=600,
                          check=True)  # fmt: skip


def test_main_job_writes_the_tables(tmp_path):
    out = run("baselines.main", "--seeds", "1", "--policies", "smo_ftc,nominal", "--no-figures", "--out", str(tmp_path))
    assert "| paper_single_fault | smo_ftc |" in out.stdout
    doc = json.loads((tmp_path / "paper_benchmark.json").read_text())
    assert {r["policy"] for r in doc["rows"]} == {"smo_ftc", "nominal"}
    assert len(doc["rows"]) == 2 * (1 + 2)  # single (1 fault) and dual (2 faults) per policy
    smo = [r for r in doc["rows"] if r["policy"] == "smo_ftc"]
    assert all(r["isolated"] == 1.0 and r["false_alarms"] == 0 and r["crashes"] == 0 for r in smo)
    assert (tmp_path / "paper_benchmark.csv").read_text().count("\n") == 7
    assert "| experiment | policy |" in (tmp_path / "paper_benchmark.md").read_text()


def test_paper_figures_and_metrics(tmp_path):
    tr = rollout("smo_ftc", "paper_dual_fault", seed=0, episode_seconds=55.0)
    paths = figures(tr, tmp_path, "dual")
    assert [p.name for p in paths] == [f"dual_{f}.png" for f in FIGURES]
    assert all(p.stat().st_size > 10_000 for p in paths)
    m = episode_metrics(tr, eval_start_s=20.0)
    assert m["crashes"] == 0 and m["false_alarms"] == 0 and len(m["faults"]) == 2
    rear, right = m["faults"]
    assert rear["motor"] == 0 and right["motor"] == 3
    assert 0 < rear["detection_delay_s"] < 1.0 and rear["isolated"] and right["isolated"]
    assert rear["estimation_rmse"] < 0.02
    assert m["act_us_per_agent_step"] > 0


def test_recovery_time():
    t = np.round(np.arange(0, 10, 0.1), 10)
    err = np.where((t >= 2.5) & (t < 4.0), 1.0, 0.0)  # a deviation from 2.5 s to 4 s
    assert _recovery_time(t, err, 2.0, 0.5, 0.3, 10.0) == 0.0  # 0.3 s below the band right after t0
    assert _recovery_time(t, err, 2.0, 0.5, 1.0, 10.0) == 2.0  # below again from 4 s, for 1 s
    assert math.isinf(_recovery_time(t, err, 2.0, 0.5, 1.0, 4.5))  # not within the window
    assert math.isinf(_recovery_time(t, np.ones_like(t), 2.0, 0.5, 1.0, 10.0))


def test_speed_benchmark_runs(tmp_path):
    out = run("baselines.bench_speed", "--only", "env", "--only", "policy", "--seconds", "0.05", "--repeats", "1",
              "--json", str(tmp_path / "b.jsonl"))  # fmt: skip
    assert "env-steps/s" in out.stdout and "smo_ftc" in out.stdout
    lines = [json.loads(x) for x in (tmp_path / "b.jsonl").read_text().splitlines()]
    assert {r["bench"] for r in lines} == {"env", "policy", "observer"}
