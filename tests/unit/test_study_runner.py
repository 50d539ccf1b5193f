"""The study runner: files, resume after interruption, tables and CLI, with a stand-in trial."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cli.main import main
from models.dataset import COLUMNS, Dataset, save_dataset
from study.grid import parse_config
from study.runner import run_study
from study.tables import read_rows
from study.testing import synthetic_trial

REPO = Path(__file__).resolve().parents[2]


def _dataset(path: Path, episodes: int = 8, steps: int = 60) -> Path:
    rng = np.random.default_rng(0)
    cols = {name: [] for name, _ in COLUMNS}
    for e in range(episodes):
        t = np.arange(steps, dtype=float)
        cte = 6.0 * np.sin(t / 9.0 + e) * (e % 2)
        he = 4.0 * np.cos(t / 7.0 + e)
        vals = {
            "episode": np.full(steps, e), "t_s": t, "period": np.full(steps, e % 3),
            "cloud": np.full(steps, e % 4), "start_cte_m": np.full(steps, cte[0]),
            "start_he_deg": np.full(steps, he[0]), "cte_est_m": cte + rng.normal(0, 0.3, steps),
            "he_est_deg": he + rng.normal(0, 0.3, steps), "cte_act_m": cte, "he_act_deg": he,
            "y_cte_m": np.abs(cte) - 5.0, "y_he_deg": np.abs(he) - 5.0,
            "lat_deg": np.zeros(steps), "lon_deg": np.zeros(steps),
            "heading_deg": np.zeros(steps), "speed_mps": np.full(steps, 5.0),
        }  # fmt: skip
        for k, v in vals.items():
            cols[k].append(v)
    arrays = {name: np.concatenate(cols[name]).astype(dtype) for name, dtype in COLUMNS}
    save_dataset(Dataset(arrays, 1.0, 0, "test"), path)
    return path


def _config(ds: Path, **over):
    raw = {
        "name": "unit",
        "dataset": {"path": str(ds)},
        "models": ["tft", "mqcnn"],
        "targets": ["cte", "he"],
        "horizons": [3, 6],
        "context_multipliers": [1, 3],
        "reference": {"h": 3, "cm": 3},
        "repetitions": 3,
        "hpsearch": {
            "strategy": "grid", "runs_per_candidate": 2,
            "space": {"common": {"lr": [1e-4, 1e-3, 1e-2]}},
        },
    }  # fmt: skip
    raw.update(over)
    return parse_config(raw)


@pytest.fixture
def ds(tmp_path):
    return _dataset(tmp_path / "ds.parquet")


class Counting:
    def __init__(self):
        self.calls = []

    def __call__(self, trial, arg, options):
        self.calls.append(trial.trial_id)
        return synthetic_trial(trial, arg, options)


def test_study_writes_every_output_with_one_row_per_run(tmp_path, ds):
    out = tmp_path / "study"
    o = run_study(_config(ds), out, trial_fn=synthetic_trial, progress=False)
    assert (o.hp_trials, o.final_trials, o.ran, o.skipped) == (24, 48, 72, 0)
    for name in ("config.yaml", "hp_results.csv", "best_hparams.json", "results.csv",
                 "per_scenario.csv", "tables.md", "rq3_cte.png", "rq4_he.png"):  # fmt: skip
        assert (out / name).is_file(), name
    rows = read_rows(out / "results.csv")
    assert len(rows) == 48 and {r["stage"] for r in rows} == {"final"}
    assert len(read_rows(out / "hp_results.csv")) == 24
    # the synthetic val_loss prefers lr 1e-3, which the selection must find
    best = json.loads((out / "best_hparams.json").read_text())
    assert all(b["hparams"]["lr"] == 1e-3 for b in best)


def test_resume_runs_only_missing_stale_or_corrupt_trials(tmp_path, ds):
    # Trials and rows are under test here, not tables and plots (their own tests below).
    out, quick = tmp_path / "study", {"progress": False, "write_tables": False}
    run_study(_config(ds), out, trial_fn=synthetic_trial, **quick)
    before = (out / "results.csv").read_text()
    files = sorted((out / "trials").glob("final-*.json"))
    files[0].unlink()
    files[1].write_text('{"trial_id": "half-writ')
    counting = Counting()
    o = run_study(_config(ds), out, trial_fn=counting, **quick)
    assert sorted(counting.calls) == sorted([files[0].stem, files[1].stem])
    assert o.ran == 2 and o.skipped == 70
    assert (out / "results.csv").read_text() == before  # same seeds, same rows
    # a changed config (more repetitions) runs only the new trials
    counting = Counting()
    run_study(_config(ds, repetitions=4), out, trial_fn=counting, **quick)
    assert len(counting.calls) == 2 * 2 * 4 and all(c.endswith("-r3") for c in counting.calls)


_KILLABLE = """
import sys
from study.grid import load_config
from study.runner import run_study
from study.testing import slow_synthetic_trial
run_study(load_config(sys.argv[1]), sys.argv[2], trial_fn=slow_synthetic_trial, progress=False)
"""


def test_study_killed_mid_run_resumes_without_redoing_finished_trials(tmp_path, ds):
    import yaml

    cfg_path = tmp_path / "study.yaml"
    cfg = _config(ds)
    cfg_path.write_text(yaml.safe_dump(cfg.source))
    out = tmp_path / "study"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-c", _KILLABLE, str(cfg_path), str(out)], env=env)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "trials").glob("*.json"))) < 5:
            assert proc.poll() is None, "study ended before it could be killed"
            assert time.monotonic() < deadline, "no trials finished within 60 s"
            time.sleep(0.05)
        proc.kill()
    finally:
        proc.wait(timeout=30)
    finished = {p.stem for p in (out / "trials").glob("*.json")}
    assert 5 <= len(finished) < 72
    counting = Counting()
    o = run_study(cfg, out, trial_fn=counting, progress=False, write_tables=False)
    assert not finished & set(counting.calls)
    assert o.ran == 72 - len(finished) and len(read_rows(out / "results.csv")) == 48


def test_tables_have_the_studys_sections_and_bold_the_best(tmp_path, ds):
    from study.tables import write_tables

    out = tmp_path / "study"
    cfg = _config(ds)
    run_study(cfg, out, trial_fn=synthetic_trial, progress=False, write_tables=False)
    md = write_tables(out, cfg, plot=False).read_text()  # the text; the plots: the test above
    for heading in ("## Hyper-parameters", "## RQ1", "RQ1 statistics", "## RQ2", "RQ2 statistics",
                    "## RQ3", "## RQ4", "Peak inference memory (MB)", "Mean latency (ms)"):  # fmt: skip
        assert heading in md, heading
    # the stand-in makes TFT's q-Risk lowest: its row is the bold one
    rq1 = md.split("## RQ1")[1].split("### ACT_he")[0]
    tft = next(line for line in rq1.splitlines() if line.startswith("| TFT"))
    mq = next(line for line in rq1.splitlines() if line.startswith("| MQCNN"))
    assert tft.count("**") == 14 and "**" not in mq
    assert "| MQCNN | TFT |" in md  # every pair, in the paper's order
    assert " ± " in tft
    assert "Published (paper, h=3, cm=3, 30 runs)" in rq1


def test_cli_study_and_explain(tmp_path, ds, capsys, monkeypatch):
    import yaml

    import study.runner as runner

    cfg_path = tmp_path / "study.yaml"
    cfg_path.write_text(yaml.safe_dump(_config(ds).source))
    monkeypatch.setattr(runner, "execute_trial", synthetic_trial)
    out = tmp_path / "cli"
    assert main(["study", "--config", str(cfg_path), "--out", str(out), "--no-progress"]) == 0
    assert "72 run now" in capsys.readouterr().out
    assert main(["explain", "--results", str(out), "--quantile", "0.95"]) == 0
    text = capsys.readouterr().out
    assert "R^2 = " in text and "lowest-F3 leaves" in text


def test_cli_user_mistakes_are_one_line_and_status_2(tmp_path, capsys):
    assert main(["study", "--config", str(tmp_path / "nope.yaml"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "study config not found" in err
    assert main(["explain", "--results", str(tmp_path)]) == 2
    assert "per_scenario.csv" in capsys.readouterr().err


def test_a_trial_that_cannot_train_is_an_error_naming_the_trial(tmp_path, ds, capsys):
    import yaml

    cfg = _config(ds, models=["seq2seq"], targets=["cte"], horizons=[12], context_multipliers=[9],
                  reference={"h": 12, "cm": 9}, hpsearch={"strategy": "none"})  # fmt: skip
    cfg_path = tmp_path / "study.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg.source))
    code = main(["study", "--config", str(cfg_path), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "trial final-seq2seq-cte-h12-cm9-best-r0" in err and "too short" in err


def test_published_tables_match_the_papers_headline_numbers():
    from study.published import PUBLISHED

    # DESIGN.md: TFT, h=3, cm=3: F3 0.994 (cte, q=0.975) and 0.785 (he, q=0.975)
    assert PUBLISHED[("f3", "cte", "tft")]["0.975"] == (0.994, 0.0001)
    assert PUBLISHED[("f3", "he", "tft")]["0.975"] == (0.785, 0.0064)
    assert PUBLISHED[("qrisk", "he", "deepar")]["0.005"] == (0.041, 0.0022)
    assert len(PUBLISHED) == 2 * 4 * 6


def test_cli_dry_run_counts_the_paper_protocol_without_running_it(tmp_path, capsys):
    cfg = str(REPO / "configs" / "study_paper.yaml")
    assert main(["study", "--config", cfg, "--out", str(tmp_path / "p"), "--dry-run"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert (plan["hp_trials"], plan["final_trials"]) == (12960, 1440)
    assert not (tmp_path / "p").exists()
