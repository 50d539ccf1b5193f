"""The demo's figure (matplotlib Agg, to a file): what happened, what was forecast, when the
monitor warned and acted, against the counterfactual run without any action."""

from __future__ import annotations

from pathlib import Path


def plot_demo(result, path: str | Path) -> str:
    """Write the figure of a ``harness.demo.DemoResult`` to ``path`` (PNG); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    cf = result.counterfactual
    end = max([t for t, *_ in result.truth] or [60.0])
    cut = [i for i, t in enumerate(cf.t_s) if t <= end + 5]
    ax1.plot(
        [cf.t_s[i] for i in cut],
        [cf.cte_m[i] for i in cut],
        "--",
        color="grey",
        label="cte without action (counterfactual)",
    )
    if result.truth:
        ax1.plot(
            [t for t, _, _ in result.truth],
            [c for _, c, _ in result.truth],
            color="C0",
            label="cte actual (telemetry)",
        )
    for y in (-5.0, 5.0):
        ax1.axhline(y, color="red", lw=0.8)
    ax1.set_ylabel("cte (m, > 0 left)")
    ax1.legend(loc="upper left", fontsize=8)
    cyc = result.cycles
    t = [c[0] for c in cyc]
    for ax, col, fcol, name, unit in ((ax2, 1, 3, "CTE", "m"), (ax3, 2, 4, "HE", "deg")):
        ax.plot(t, [c[col] for c in cyc], ".-", color="C0", label=f"{name} metric y (fused)")
        ft = [c[0] for c in cyc if c[fcol] is not None]
        fv = [c[fcol] for c in cyc if c[fcol] is not None]
        ax.plot(
            ft, fv, ".", color="C1", label="forecast: max over horizon of the decision quantile"
        )
        ax.axhline(0.0, color="red", lw=0.8)
        ax.set_ylabel(f"y = |{name.lower()}| - 5 ({unit})")
        ax.legend(loc="upper left", fontsize=8)
    d = result.to_json_dict()
    for ax in (ax1, ax2, ax3):
        if d["first_warning_s"] is not None:
            ax.axvline(d["first_warning_s"], color="orange", lw=1.2)
        for tm, _mode in d.get("mode_changes") or ():
            ax.axvline(tm, color="green", lw=1.2, ls=":")
        if d["first_violation_s"] is not None:
            ax.axvline(d["first_violation_s"], color="red", lw=1.0, ls="--")
    ax3.set_xlabel(
        "simulated time (s)   orange: first warning received, green: mode change, "
        "red dashed: first violation"
    )
    fig.suptitle(
        f"companion demo: seed {d['scenario_seed']} {d['profile']}, action "
        f"{d['action'] or 'none'}, lead {d['lead_time_s']} s, prevented {d['prevented']}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)
