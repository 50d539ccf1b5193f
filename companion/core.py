"""The pure decision core: typed samples in, a CycleResult out. No I/O, no wall clock.

Live app, replay and simulator all drive the same :class:`MonitorCore`:

    core = MonitorCore(cfg, {Requirement.CTE: cte_model, Requirement.HE: he_model})
    for sample in samples:                  # mavlink_io.samples types, t_ns on the driver clock
        result = core.feed(sample)          # a CycleResult on a control cycle, else None
        ...
        result = core.poll(now_ns)          # call periodically: fixed-rate cycles, health

Time comes only from sample ``t_ns`` and the ``now_ns`` argument, so the same inputs give the
same decisions. The one exception is the forecaster compute time, measured with the injected
``clock_ns`` against the deadline; pass a fake clock (e.g. ``lambda: 0``) for bit-exact
replays.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from companion.config import MonitorConfig
from companion.decisions import CycleResult, Requirement
from companion.scenario import CloudCover
from mavlink_io.samples import Sample
from models.api import Forecaster


class MonitorCore:
    """One monitor: fusion, episode tracking, windows, forecasters, policy, health.

    - ``config``: validated :class:`MonitorConfig`.
    - ``forecasters``: one per enabled requirement; ``predict(window)`` -> (h, Q) in the
      requirement's units (m for CTE, deg for HE). A model whose ``spec`` does not match the live
      inputs (schema, target, quantile level) is not called: the requirement is DISABLED and
      health reports SCHEMA_MISMATCH (an alert at the first cycle), never a silent guess.
    - ``clock_ns``: monotonic timer used ONLY to measure forecaster compute time against
      ``config.health.forecaster_deadline_ms`` (default ``time.perf_counter_ns``).

    Control cycles: in ``ControlMode.ON_ESTIMATOR`` each valid new EstimatorOutput given to
    :meth:`feed` runs one; in ``FIXED_RATE`` :meth:`poll` runs one every ``1/rate_hz`` s.
    """

    def __init__(
        self,
        config: MonitorConfig,
        forecasters: Mapping[Requirement, Forecaster],
        clock_ns: Callable[[], int] | None = None,
    ) -> None:
        self.config = config
        self._clock_ns = clock_ns or time.perf_counter_ns
        raise NotImplementedError("MonitorCore is being implemented (issue 4, H4)")

    def feed(self, sample: Sample) -> CycleResult | None:
        """Ingest one typed sample (PositionFix, Attitude, HudSample, GpsStatus, SystemTime,
        EkfStatus, VehicleState, EstimatorOutput). Samples must come in non-decreasing
        ``t_ns`` order (an older one is counted and ignored). Returns the CycleResult when the
        sample triggered a control cycle, else None."""
        raise NotImplementedError

    def poll(self, now_ns: int) -> CycleResult | None:
        """Advance the core's notion of time to ``now_ns`` (driver clock, ns). Runs a fixed-rate
        control cycle when one is due; otherwise returns a CycleResult with trigger HEALTH only
        when a health issue appeared or cleared (staleness), else None."""
        raise NotImplementedError

    def set_cloud_cover(self, cloud: CloudCover) -> None:
        """Runtime override of the cloud-cover covariate; applies from the next taxi run."""
        raise NotImplementedError
