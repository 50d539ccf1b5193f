"""results.csv -> tables.md: the study's tables, in the paper's layout and number formats.

- Hyper-parameters: value ranges and the chosen value per requirement (paper Table HyperParams).
- RQ1: q-Risk, mean +- half the 95% CI per model and quantile, at the reference window; then
  Mann-Whitney U p and Vargha-Delaney A12 of q-Risk for every model pair.
- RQ2: FN, FP, precision, recall, F3 for q >= 0.5 at the reference window; p and A12 of F3.
- RQ3: q-Risk, precision, recall, F3 at ``rq3_quantile`` against h for each cm (table + PNG).
- RQ4: model memory, peak inference memory and mean latency per window configuration.
Best values are in bold (lowest q-Risk, highest F3), as in the paper.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from study.grid import StudyConfig
from study.schema import qkey, violation_quantiles
from study.stats import compare, mean_ci

NAMES = {"tft": "TFT", "mqcnn": "MQCNN", "seq2seq": "Seq2Seq", "deepar": "DeepAR"}
PAPER_ORDER = ("seq2seq", "deepar", "mqcnn", "tft")
TEXT_COLUMNS = {"stage", "trial_id", "model", "target", "hparams", "device"}


def read_rows(path: Path) -> list[dict]:
    """CSV rows with numbers parsed (empty cells become NaN)."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        d: dict = {}
        for k, v in r.items():
            if k in TEXT_COLUMNS:
                d[k] = v
            else:
                try:
                    d[k] = float(v) if v != "" else math.nan
                except ValueError:
                    d[k] = v
        out.append(d)
    return out


def _select(rows: Sequence[dict], **where) -> list[dict]:
    return [r for r in rows if all(r[k] == v for k, v in where.items())]


def _values(rows: Sequence[dict], col: str) -> list[float]:
    return [float(r[col]) for r in rows]


def _fmt(mean: float, half: float, digits: int, half_digits: int) -> str:
    if math.isnan(mean):
        return "n/a"
    h = "n/a" if math.isnan(half) else f"{half:.{half_digits}f}"
    return f"{mean:.{digits}f} ± {h}"


def _cell(rows, col, digits=3, half_digits=4) -> tuple[str, float]:
    m = mean_ci(_values(rows, col))
    return _fmt(m.mean, m.half_width, digits, half_digits), m.mean


def _bold_best(cells: list[tuple[str, float]], lower_is_better: bool) -> list[str]:
    means = [m for _, m in cells if not math.isnan(m)]
    if not means:
        return [c for c, _ in cells]
    best = min(means) if lower_is_better else max(means)
    return [f"**{c}**" if not math.isnan(m) and m == best else c for c, m in cells]


def _table(header: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return lines + [""]


def _ordered_models(models: Sequence[str]) -> list[str]:
    return [m for m in PAPER_ORDER if m in models]


def _metric_block(
    rows, models, target, h, cm, cols: Sequence[tuple[str, str]], digits, half_digits, lower
) -> list[list[str]]:
    cells = {}
    for m in models:
        sel = _select(rows, model=m, target=target, horizon=float(h), context_multiplier=float(cm))
        cells[m] = [
            _cell(sel, c, digits, half_digits) if sel else ("n/a", math.nan) for _, c in cols
        ]
    body = []
    per_col = list(zip(*[cells[m] for m in models], strict=True))
    bolded = (
        [_bold_best(list(col), lower) for col in per_col] if lower is not None else
        [[c for c, _ in col] for col in per_col]
    )  # fmt: skip
    for i, m in enumerate(models):
        body.append([NAMES[m], *[bolded[j][i] for j in range(len(cols))]])
    return body


def _pairs_block(rows, models, target, h, cm, cols: Sequence[tuple[str, str]]) -> list[list[str]]:
    body = []
    for a, b in itertools.combinations(models, 2):
        ra = _select(rows, model=a, target=target, horizon=float(h), context_multiplier=float(cm))
        rb = _select(rows, model=b, target=target, horizon=float(h), context_multiplier=float(cm))
        line = [NAMES[a], NAMES[b]]
        for _, c in cols:
            cmp = compare(_values(ra, c), _values(rb, c))
            line += [_num(cmp.p_value, "{:.2e}"), _num(cmp.a12, "{:.2f}")]
        body.append(line)
    return body


def _published(metric: str, target: str, models, cols, digits: int, half_digits: int) -> list[str]:
    """The paper's table for ``metric`` beside ours (its window and 30 runs), if it has one."""
    from study import published

    body = []
    for m in models:
        pub = published.PUBLISHED.get((metric, target, m))
        if pub is None:
            continue
        cells = [pub.get(c.removeprefix("q=")) for c, _ in cols]
        body.append([NAMES[m], *[_fmt(*v, digits, half_digits) if v else "n/a" for v in cells]])
    if not body:
        return []
    h, cm = published.WINDOW
    note = f"Published (paper, h={h}, cm={cm}, {published.REPETITIONS} runs):"
    return [note, "", *_table(["Model", *[c for c, _ in cols]], body)]


def _num(x: float, fmt: str) -> str:
    return "n/a" if math.isnan(x) else fmt.format(x)


def hparams_section(out_dir: Path, config: StudyConfig) -> list[str]:
    path = out_dir / "best_hparams.json"
    best = json.loads(path.read_text()) if path.is_file() else []
    ref = config.reference
    lines = [
        "## Hyper-parameters",
        "",
        f"Search: {config.hpsearch.strategy}, {config.hpsearch.runs_per_candidate} runs per "
        f"candidate on the validation part; chosen at window h={ref[0]}, cm={ref[1]}"
        + (
            " (tuned per window)."
            if config.hpsearch.per_window
            else " and reused for every window."
        ),
        "",
    ]
    header = ["Model", "Hyper-parameter", "Value range", *[f"ACT_{t}" for t in config.targets]]
    body = []
    for m in _ordered_models(config.models):
        space = dict(config.hpsearch.space_for(m))
        chosen = {
            b["target"]: b["hparams"]
            for b in best
            if b["model"] == m and (b["horizon"], b["context_multiplier"]) == tuple(ref)
        }
        names = sorted(set(space) | {k for hp in chosen.values() for k in hp})
        for name in names:
            rng = ", ".join(str(v) for v in space.get(name, ())) or "fixed"
            body.append(
                [
                    NAMES[m],
                    name,
                    rng,
                    *[str(chosen.get(t, {}).get(name, "default")) for t in config.targets],
                ]
            )
    if not body:
        body.append(["(all)", "(model presets)", "fixed", *["default" for _ in config.targets]])
    return lines + _table(header, body)


def rq1_rq2_sections(rows, config: StudyConfig, quantiles: Sequence[float]) -> list[str]:
    models = _ordered_models(config.models)
    h, cm = config.reference
    n = len(_select(rows, model=models[0], target=config.targets[0], horizon=float(h),
                    context_multiplier=float(cm)))  # fmt: skip
    vq = violation_quantiles(quantiles)
    qcols = [(f"q={qkey(q)}", f"qrisk_{qkey(q)}") for q in quantiles]
    out = [f"## RQ1: safety-metric forecast accuracy (h={h}, cm={cm})", ""]
    out += [f"q-Risk, mean ± half the 95% CI over {n} runs; lowest in bold.", ""]
    for t in config.targets:
        out += [f"### ACT_{t}", ""]
        body = _metric_block(rows, models, t, h, cm, qcols, 3, 4, lower=True)
        out += _table(["Model", *[c for c, _ in qcols]], body)
        out += _published("qrisk", t, models, qcols, 3, 4)
    out += ["### RQ1 statistics: Mann-Whitney U p and Vargha-Delaney A12 of q-Risk", ""]
    out += [
        "A12 is P(q-Risk of A > q-Risk of B); above 0.71 means B is better with a large effect.",
        "",
    ]
    header = ["A", "B", *[x for c, _ in qcols for x in (f"p {c}", f"A12 {c}")]]
    for t in config.targets:
        out += [f"ACT_{t}", ""]
        out += _table(header, _pairs_block(rows, models, t, h, cm, qcols))

    out += [f"## RQ2: safety-violation prediction accuracy (h={h}, cm={cm})", ""]
    out += [f"Mean ± half the 95% CI over {n} runs; highest F3 in bold.", ""]
    for t in config.targets:
        out += [f"### ACT_{t}", ""]
        for metric, digits, half_digits in (
            ("fn", 1, 1), ("fp", 1, 1), ("precision", 3, 4), ("recall", 3, 4), ("f3", 3, 4)
        ):  # fmt: skip
            cols = [(f"q={qkey(q)}", f"{metric}_{qkey(q)}") for q in vq]
            lower = None if metric != "f3" else False
            body = _metric_block(rows, models, t, h, cm, cols, digits, half_digits, lower)
            out += [f"{metric.upper() if len(metric) == 2 else metric.capitalize()}", ""]
            out += _table(["Model", *[c for c, _ in cols]], body)
            out += _published(metric, t, models, cols, digits, half_digits)
    out += ["### RQ2 statistics: Mann-Whitney U p and Vargha-Delaney A12 of F3", ""]
    out += ["A12 is P(F3 of A > F3 of B).", ""]
    fcols = [(f"q={qkey(q)}", f"f3_{qkey(q)}") for q in vq]
    header = ["A", "B", *[x for c, _ in fcols for x in (f"p {c}", f"A12 {c}")]]
    for t in config.targets:
        out += [f"ACT_{t}", ""]
        out += _table(header, _pairs_block(rows, models, t, h, cm, fcols))
    return out


RQ3_METRICS = (("q-Risk", "qrisk"), ("Precision", "precision"), ("Recall", "recall"), ("F3", "f3"))
RQ4_METRICS = (
    ("Model memory (MB)", "model_mb", 3),
    ("Peak inference memory (MB)", "peak_inference_mb", 2),
    ("Mean latency (ms)", "latency_ms_mean", 3),
)


def rq3_section(rows, config: StudyConfig, out_dir: Path, plot: bool) -> list[str]:
    models = _ordered_models(config.models)
    q = qkey(config.rq3_quantile)
    out = [f"## RQ3: sensitivity to the window (q={q})", ""]
    for t in config.targets:
        out += [f"### ACT_{t}", ""]
        header = ["Model", "h", "cm", *[name for name, _ in RQ3_METRICS]]
        body = []
        for m in models:
            for h, cm in config.windows:
                sel = _select(
                    rows, model=m, target=t, horizon=float(h), context_multiplier=float(cm)
                )
                cells = [_cell(sel, f"{c}_{q}")[0] if sel else "n/a" for _, c in RQ3_METRICS]
                body.append([NAMES[m], str(h), str(cm), *cells])
        out += _table(header, body)
        if plot:
            name = f"rq3_{t}.png"
            _plot_grid(rows, config, t, [(n, f"{c}_{q}") for n, c in RQ3_METRICS], out_dir / name)
            out += [f"![RQ3 ACT_{t}]({name})", ""]
    return out


def rq4_section(rows, config: StudyConfig, out_dir: Path, plot: bool) -> list[str]:
    models = _ordered_models(config.models)
    devices = sorted({str(r.get("device", "")) for r in rows} - {""})
    out = ["## RQ4: latency and memory", ""]
    out += [
        f"Measured on {', '.join(devices) or 'n/a'}. Model memory: parameter and buffer bytes "
        "(what loading it onto a device allocates). Peak inference memory: growth "
        "over the baseline while forecasting the whole test part in batches (CPU: sampled RSS, "
        "approximate; CUDA: max allocated). Latency: one window at a time, as the monitor runs.",
        "",
    ]
    for t in config.targets:
        out += [f"### ACT_{t}", ""]
        header = ["Model", "h", "cm", *[name for name, _, _ in RQ4_METRICS]]
        body = []
        for m in models:
            for h, cm in config.windows:
                sel = _select(
                    rows, model=m, target=t, horizon=float(h), context_multiplier=float(cm)
                )
                cells = [_cell(sel, c, d, d)[0] if sel else "n/a" for _, c, d in RQ4_METRICS]
                body.append([NAMES[m], str(h), str(cm), *cells])
        out += _table(header, body)
        if plot:
            name = f"rq4_{t}.png"
            _plot_grid(rows, config, t, [(n, c) for n, c, _ in RQ4_METRICS], out_dir / name)
            out += [f"![RQ4 ACT_{t}]({name})", ""]
    return out


def _plot_grid(rows, config: StudyConfig, target: str, metrics, path: Path) -> None:
    """One row per metric, one column per cm; x = h; a line per model with 95% CI bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cms = config.context_multipliers
    fig, axes = plt.subplots(
        len(metrics), len(cms), figsize=(3.2 * len(cms), 2.4 * len(metrics)), squeeze=False
    )
    for i, (label, col) in enumerate(metrics):
        for j, cm in enumerate(cms):
            ax = axes[i][j]
            for m in _ordered_models(config.models):
                xs, ys, es = [], [], []
                for h in config.horizons:
                    sel = _select(
                        rows, model=m, target=target, horizon=float(h), context_multiplier=float(cm)
                    )
                    if sel:
                        s = mean_ci(_values(sel, col))
                        xs.append(h)
                        ys.append(s.mean)
                        es.append(0.0 if math.isnan(s.half_width) else s.half_width)
                ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=NAMES[m])
            ax.set_xticks(list(config.horizons))
            if i == 0:
                ax.set_title(f"cm={cm}")
            if i == len(metrics) - 1:
                ax.set_xlabel("h (steps)")
            if j == 0:
                ax.set_ylabel(label)
    axes[0][0].legend(fontsize="small")
    fig.suptitle(f"ACT_{target}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def render_tables(
    rows: Sequence[dict],
    config: StudyConfig,
    out_dir: Path,
    quantiles: Sequence[float],
    plot: bool = True,
) -> str:
    """The whole tables.md text (and the PNGs beside it when ``plot``)."""
    if not rows:
        return f"# Study {config.name}\n\nNo finished runs.\n"
    n_runs = len(rows)
    lines = [
        f"# Study `{config.name}`: tables",
        "",
        f"{n_runs} test runs; models {', '.join(NAMES[m] for m in _ordered_models(config.models))}; "
        f"requirements {', '.join(config.targets)}; windows (h, cm) "
        f"{', '.join(str(w) for w in config.windows)}; {config.repetitions} repetitions.",
        "",
        _protocol_note(config),
        "",
    ]
    sections: list[Callable[[], list[str]]] = [
        lambda: hparams_section(out_dir, config),
        lambda: rq1_rq2_sections(rows, config, quantiles),
        lambda: rq3_section(rows, config, out_dir, plot),
        lambda: rq4_section(rows, config, out_dir, plot),
    ]
    for make in sections:
        lines += make()
    return "\n".join(lines)


def _protocol_note(config: StudyConfig) -> str:
    if config.refit:
        fit = (
            "each final run is refitted on the training + validation parts (as the paper does) "
            "for a fixed number of epochs, the chosen candidate's median best epoch in the hp "
            "stage, keeping the last weights,"
        )
    else:
        fit = (
            "each final run is fitted on the training part with early stopping on the "
            "validation part (refit: false; the paper refits the chosen candidate on both),"
        )
    subset = (
        f" (the first {config.eval_max_episodes} test episodes only)"
        if config.eval_max_episodes
        else ""
    )
    return f"Protocol note: {fit} and scored on the test part{subset} with rolling windows."


def write_tables(out_dir: str | Path, config: StudyConfig, plot: bool = True) -> Path:
    """Read ``out_dir/results.csv``, write ``out_dir/tables.md`` (and plots); return its path."""
    from models.api import QUANTILES

    out = Path(out_dir)
    rows = [r for r in read_rows(out / "results.csv") if r["stage"] == "final"]
    text = render_tables(rows, config, out, QUANTILES, plot)
    path = out / "tables.md"
    path.write_text(text)
    return path
