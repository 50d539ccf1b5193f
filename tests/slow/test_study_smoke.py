"""configs/study_smoke.yaml end to end through the CLI: real training, tables, explain."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def _companion(*args: str, timeout: float) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def test_smoke_study_runs_end_to_end_and_resumes_instantly(tmp_path):
    out = tmp_path / "smoke"
    res = _companion("study", "--config", "configs/study_smoke.yaml", "--out", str(out),
                     "--no-progress", timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    assert "8 hp trials, 32 final trials (40 run now, 0 already done)" in res.stdout
    with (out / "results.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 32
    for r in rows:
        assert 0.0 <= float(r["f3_0.995"]) <= 1.0 or r["f3_0.995"] == "nan"
        assert float(r["qrisk_0.5"]) >= 0.0 and float(r["model_mb"]) > 0.0
        assert float(r["latency_ms_mean"]) > 0.0
    md = (out / "tables.md").read_text()
    for heading in (
        "## RQ1",
        "RQ1 statistics",
        "## RQ2",
        "## RQ3",
        "## RQ4",
        "| Seq2Seq | MQCNN |",
    ):
        assert heading in md
    assert (out / "rq3_cte.png").stat().st_size > 1000
    # Its time budget (about 2 minutes) is a benchmark's goal: python -m bench.study_smoke.

    again = _companion("study", "--config", "configs/study_smoke.yaml", "--out", str(out),
                       "--no-progress", timeout=120)  # fmt: skip
    assert again.returncode == 0 and "(0 run now, 40 already done)" in again.stdout

    exp = _companion("explain", "--results", str(out), "--target", "cte", "--quantile", "0.95",
                     timeout=120)  # fmt: skip
    assert exp.returncode == 0, exp.stderr
    assert "R^2 = " in exp.stdout
