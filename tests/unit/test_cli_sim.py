"""CLI of the sim room: sim, dataset generate/stats/from-logs; user errors exit 2, one line."""

import json

import pytest

from cli.main import main


def _run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_sim_prints_summary_json_and_writes_plot(tmp_path, capsys):
    png = tmp_path / "ep.png"
    rc, out, _ = _run(["sim", "--seed", "2", "--json", "--plot", str(png)], capsys)
    assert rc == 0
    s = json.loads(out)
    assert {
        "duration_s",
        "max_abs_cte_m",
        "max_abs_he_deg",
        "cte_violation_s",
        "he_violation_s",
    } <= set(s)
    assert 150 < s["duration_s"] < 250
    assert png.stat().st_size > 10_000


def test_sim_text_summary_and_scenario_overrides(capsys):
    rc, out, _ = _run(["sim", "--seed", "1", "--period", "night", "--start-he", "3"], capsys)
    assert rc == 0 and "night" in out and "start he 3.0 deg" in out and "violations" in out


def test_dataset_generate_then_stats_json(tmp_path, capsys):
    p = tmp_path / "d.parquet"
    rc, out, _ = _run(
        [
            "dataset",
            "generate",
            "--scenarios",
            "3",
            "--seed",
            "4",
            "--out",
            str(p),
            "--workers",
            "1",
            "--quiet",
        ],
        capsys,
    )
    assert rc == 0 and "3 episodes" in out
    rc, out, _ = _run(["dataset", "stats", str(p), "--json"], capsys)
    st = json.loads(out)
    assert st["episodes"] == 3 and st["dt_s"] == 1.0
    for key in ("mean_duration_s", "frac_cte_violation_test", "frac_he_violation_test"):
        assert key in st
    for period in ("morning", "afternoon", "night"):
        assert {"cte_err_sd_m", "he_err_sd_deg", "err_corr"} <= set(st["estimator_error"][period])


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["dataset", "stats", "/nonexistent/x.parquet"], "not found"),
        (["dataset", "generate", "--scenarios", "0", "--out", "x.parquet"], "--scenarios"),
        (
            ["dataset", "generate", "--scenarios", "2", "--workers", "0", "--out", "x.parquet"],
            "--workers",
        ),
        (["sim", "--start-he", "25"], "--start-he"),
    ],
)
def test_user_errors_exit_2_with_one_line(argv, needle, capsys):
    rc, out, err = _run(argv, capsys)
    assert rc == 2
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err


def test_corrupt_dataset_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"PAR1 this is not parquet")
    rc, _, err = _run(["dataset", "stats", str(bad)], capsys)
    assert rc == 2 and err.count("\n") == 1 and "not a readable Parquet" in err


@pytest.mark.parametrize(
    "argv", [["sim", "--seed", "x"], ["dataset", "generate", "--scenarios", "2"]]
)
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_sim_episode_reproduces_the_dataset_episode(tmp_path, capsys):
    from models.dataset import load_dataset

    p = tmp_path / "d.parquet"
    main(
        [
            "dataset",
            "generate",
            "--scenarios",
            "4",
            "--seed",
            "9",
            "--out",
            str(p),
            "--quiet",
            "--workers",
            "1",
        ]
    )
    capsys.readouterr()
    ep = load_dataset(p).episode(2)
    rc, out, _ = _run(
        ["sim", "--seed", "9", "--episode", "2", "--scenarios", "4", "--json"], capsys
    )
    s = json.loads(out)
    assert rc == 0
    assert s["duration_s"] == float(ep["t_s"][-1])
    # the summary's float64 maximum against the float32 column: one rounding, u32 relative
    want = float(abs(ep["cte_act_m"]).max())
    assert s["max_abs_cte_m"] == pytest.approx(want, rel=2.0**-24, abs=0)
    rc, _, err = _run(["sim", "--seed", "9", "--episode", "4", "--scenarios", "4"], capsys)
    assert rc == 2 and "--episode" in err
