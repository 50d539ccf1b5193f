"""evaluate(): report layout, baselines, and consistency with a hand-made forecaster."""

import json

import numpy as np

from models.api import QUANTILES, FeatureSchema, ForecastSpec
from models.evaluate import choose_margin, evaluate, qkey
from models.synthetic import make_dataset
from models.windowing import Part, make_windows

DS = make_dataset(12, 60, seed=4)


class Persistence:
    """Forecasts the current metric for every step and quantile."""

    spec = ForecastSpec("persistence", "cte", 3, 3, 1.0, QUANTILES, FeatureSchema.for_target("cte"))

    def predict(self, window):
        return np.repeat(np.asarray(window.y_past)[-1], 3 * len(QUANTILES)).reshape(3, -1)

    def predict_batch(self, batch):
        last = np.asarray(batch.y_past)[:, -1]
        return np.broadcast_to(last[:, None, None], (len(last), 3, len(QUANTILES))).copy()


def test_persistence_forecaster_scores_exactly_like_the_persistence_baseline():
    report = evaluate(Persistence(), DS)
    base = report.baselines["persistence"]
    for q in (0.5, 0.95, 0.995):
        v = report.violation[q]
        assert (v.tp, v.fp, v.fn, v.tn) == (base.tp, base.fp, base.fn, base.tn)
        assert v.lead_time_s == base.lead_time_s


def test_reactive_margin_is_the_validation_f3_maximiser():
    val = make_windows(DS, FeatureSchema.for_target("cte"), 9, 3, Part.VAL)
    m = choose_margin(val, 1.0)
    report = evaluate(Persistence(), DS)
    assert report.baselines["reactive"].margin == m
    # widening the margin never loses recall on the same windows
    from models.evaluate import _reactive

    test = make_windows(DS, FeatureSchema.for_target("cte"), 9, 3, Part.TEST)
    assert _reactive(test, m + 1.0, 1.0).recall >= _reactive(test, m, 1.0).recall


def test_report_json_has_the_specified_keys():
    d = json.loads(evaluate(Persistence(), DS).to_json())
    assert (
        list(d["q_risk"])
        == [qkey(q) for q in QUANTILES]
        == ["0.005", "0.025", "0.05", "0.5", "0.95", "0.975", "0.995"]
    )
    assert list(d["violation"]) == ["0.5", "0.95", "0.975", "0.995"]
    assert d["lead_time_s"] == d["violation"]["0.995"]["lead_time_s"]
    assert set(d["baselines"]) == {"reactive", "persistence"}


def test_noise_ablation_perturbs_inputs_not_truth():
    clean = evaluate(Persistence(), DS)
    noisy = evaluate(Persistence(), DS, y_noise_std=0.3, seed=1)
    assert noisy.n_windows == clean.n_windows
    v0, v1 = clean.violation[0.5], noisy.violation[0.5]
    assert v0.tp + v0.fn == v1.tp + v1.fn  # same true violations
    assert (v0.tp, v0.fp) != (v1.tp, v1.fp)


def test_events_count_runs_of_alarmed_windows_per_episode():
    from models.evaluate import timelines

    report = evaluate(Persistence(), DS)
    ev = json.loads(report.to_json())["events"]
    assert set(ev) == {"0.5", "0.95", "0.975", "0.995", "reactive"}
    test = make_windows(DS, FeatureSchema.for_target("cte"), 9, 3, Part.TEST)
    warn = test.y_past[:, -1] >= 0  # persistence: every quantile is the current value
    new_run = warn & ~np.r_[False, warn[:-1] & (test.episode[1:] == test.episode[:-1])]
    e = ev["0.995"]
    assert e["warnings"] == int(new_run.sum()) > 0
    # a warning raised while the metric is >= 0 is followed by (is in) a violation
    assert e["share_followed_by_violation"] == 1.0 and e["false_warnings"] == 0
    tl = timelines(DS, test, warn, "cte", 3, 1.0)
    assert len(tl) == len(np.unique(test.episode))
    assert sum(t.duration_s for t in tl) == len(test)
    assert e["hours"] == round(len(test) / 3600.0, 4)
