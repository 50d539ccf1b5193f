"""Loading the forecasters the monitor runs, and warming them up before the first cycle
(the live app, the CLI, the demo and the benchmarks share these)."""

from __future__ import annotations

from collections.abc import Mapping

from companion.config import MonitorConfig
from companion.decisions import Requirement
from models.api import Forecaster


def warm_up(forecasters: Mapping[Requirement, Forecaster], calls: int = 3) -> None:
    """Run each forecaster on a neutral window ``calls`` times before the loop starts: the
    first calls of a TorchScript model profile and optimise the graph (~100 ms each) and the
    first NumPy engine call touches its weights and buffers, none of which may land on the
    first live control cycles."""
    import numpy as np

    from models.api import Window

    for f in forecasters.values():
        sp = f.spec
        k = sp.context_length
        sch = sp.schema
        w = Window(
            np.zeros(k),
            np.zeros((k, len(sch.past_real))),
            np.zeros(len(sch.static_cat), dtype=np.int64),
            np.zeros(len(sch.static_real)),
        )
        for _ in range(calls):
            f.predict(w)


def load_forecasters(
    config: MonitorConfig, test_forecaster: bool = False
) -> tuple[dict[Requirement, Forecaster], dict[str, str]]:
    """The forecasters the config names (``requirements.<r>.model``: ``default:<r>`` = the
    shipped artifact, or a path), keyed by requirement, and a {requirement: description} map
    saying which model serves each (for logs and summaries).

    ``test_forecaster`` substitutes companion.testing_forecaster's analytic trend model: for
    plumbing tests only, and the description says so. A missing or mismatched artifact raises
    models.errors.ArtifactError (one line on the CLI).
    """
    out: dict[Requirement, Forecaster] = {}
    names: dict[str, str] = {}
    for req in config.enabled_requirements:
        if test_forecaster:
            from companion.testing_forecaster import TrendForecaster

            out[req] = TrendForecaster(req.value, min_sigma=0.15 if req is Requirement.CTE else 0.3)
            names[req.value] = "analytic-trend (TEST ONLY, not a trained model)"
            continue
        from companion.slots import check_spec
        from models.artifact import load, resolve
        from models.errors import ArtifactError

        spec = config.requirement(req).model
        fc = load(spec)
        why = check_spec(req, fc, config.policy_for(req).quantile)
        if why:
            raise ArtifactError(
                f"{resolve(spec)}: cannot serve {req.value} with the monitor's live inputs: {why}"
            )
        out[req] = fc
        names[req.value] = f"{fc.spec.kind} ({resolve(spec)})"
    return out, names
