"""`companion replay` and `companion dataset from-logs` as users run them (subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from replay.synth import NOMINAL, VIOLATING, synth_tlog

pytestmark = pytest.mark.integration

MODELS = ["--model", "analytic:cte", "--model", "analytic:he"]
SUMMARY_KEYS = {
    "source", "ticks", "warnings", "violations", "tp", "fp", "fn", "precision", "recall", "f3",
    "lead_times_s", "bad_packets", "wall_s", "realtime_factor", "config",
}  # fmt: skip


def _companion(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    v, n = d / "violating.tlog", d / "nominal.tlog"
    synth_tlog(v, VIOLATING)  # full run: cte violation ~120 s in
    synth_tlog(n, NOMINAL, max_s=60.0)
    return v, n


def test_replay_writes_the_report_of_one_file(tmp_path, logs):
    out = tmp_path / "rep"
    r = _companion("replay", logs[0], *MODELS, "--quantile", "0.975", "--report", out)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert set(s) >= SUMMARY_KEYS
    assert s["violations"] >= 1 and s["tp"] + s["fn"] == s["violations"]
    assert len(s["lead_times_s"]) == s["tp"]
    assert s["quantile"] == 0.975 and s["config"]["policy"]["quantile"] == 0.975
    assert json.loads((out / "summary.json").read_text())["ticks"] == s["ticks"]
    assert (out / "timeline.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "monitor.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"
    from companion.config import load_config

    assert load_config(out / "config.yaml").policy.quantile == 0.975


def test_several_files_give_one_aggregate_and_one_report_each(tmp_path, logs):
    out = tmp_path / "agg"
    # `--model A B` (one option, two paths) is the same as `--model A --model B`.
    r = _companion("replay", *logs, "--model", "analytic:cte", "analytic:he", "--report", out)
    assert r.returncode == 0, r.stderr
    agg = json.loads((out / "summary.json").read_text())
    assert agg["files"] == 2 and agg["source"] == [str(p) for p in logs]
    per = [json.loads((out / p.stem / "summary.json").read_text()) for p in logs]
    for key in ("ticks", "warnings", "violations", "tp", "fp", "fn", "bad_packets"):
        assert agg[key] == sum(p[key] for p in per)
    for p in logs:
        assert (out / p.stem / "timeline.png").is_file()
        assert (out / p.stem / "monitor.mcap").is_file()
    assert (out / "config.yaml").is_file()


@pytest.mark.parametrize(
    ("content", "message"),
    [(b"", "empty file"), (b"hello, not a log\n" * 50, "not a MAVLink log")],
)
def test_bad_log_is_one_error_line_and_status_2(tmp_path, content, message):
    p = tmp_path / "bad.bin"
    p.write_bytes(content)
    r = _companion("replay", p, *MODELS)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in r.stderr


def test_bad_quantile_is_one_error_line(logs):
    r = _companion("replay", logs[1], *MODELS, "--quantile", "1.5")
    assert r.returncode == 2 and "--quantile" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_dataset_from_logs_cli_writes_a_loadable_dataset(tmp_path, logs):
    out = tmp_path / "ds.parquet"
    r = _companion("dataset", "from-logs", *logs, "--out", out)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    from models.dataset import load_dataset

    ds = load_dataset(out)
    assert ds.n_episodes == info["episodes"] == 2
