"""Measurements of RQ4: model memory, peak inference memory, single-window latency, device.

On CPU the peak inference memory is the growth of the process's resident set, sampled every
2 ms while the whole part is forecast (approximate: allocator reuse hides some growth); on
CUDA it is the allocator's peak over the value before the call.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np


class PeakRSS:
    """Peak resident-set growth (MB) over the value at entry, sampled every ``period_s``."""

    def __init__(self, period_s: float = 0.002) -> None:
        import psutil

        self._proc = psutil.Process()
        self._period = period_s
        self._stop = threading.Event()
        self.peak_mb = 0.0
        self.samples = 0  # taken so far (a test can wait for the sampler instead of sleeping)

    def __enter__(self) -> PeakRSS:
        self._base = self._proc.memory_info().rss
        self._peak = self._base
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.is_set():
            self._peak = max(self._peak, self._proc.memory_info().rss)
            self.samples += 1
            self._stop.wait(self._period)

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._peak = max(self._peak, self._proc.memory_info().rss)
        self.peak_mb = (self._peak - self._base) / 2**20


def latency_ms(forecaster, windows, n: int) -> tuple[float, float]:
    """Mean and p99 of single-window ``predict`` over the first ``n`` windows (after warm-up)."""
    from models.api import Window

    n = min(n, len(windows))
    if n == 0:
        return math.nan, math.nan

    def window(i: int) -> Window:
        return Window(
            windows.y_past[i], windows.past_real[i], windows.static_cat[i], windows.static_real[i]
        )

    for i in range(min(5, n)):
        forecaster.predict(window(i))
    times = []
    for i in range(n):
        w = window(i)
        t0 = time.perf_counter()
        forecaster.predict(w)
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.mean(times)), float(np.percentile(times, 99))


def device_of(forecaster) -> str:
    import torch

    p = next(forecaster.module.parameters(), None)
    if p is not None and p.device.type == "cuda":
        return f"cuda:{torch.cuda.get_device_name(p.device)}"
    import platform

    return f"cpu:{platform.processor() or platform.machine()}:1-thread"


def measured(forecaster, call) -> tuple[np.ndarray, float]:
    """Run ``call()`` (a whole-part forecast); also return its peak memory growth, MB (CUDA:
    max allocated over the value before; CPU: sampled RSS growth, approximate)."""
    import torch

    p = next(forecaster.module.parameters(), None)
    if p is not None and p.device.type == "cuda":
        torch.cuda.synchronize(p.device)
        base = torch.cuda.memory_allocated(p.device)
        torch.cuda.reset_peak_memory_stats(p.device)
        pred = call()
        torch.cuda.synchronize(p.device)
        return pred, (torch.cuda.max_memory_allocated(p.device) - base) / 2**20
    with PeakRSS() as peak:
        pred = call()
    return pred, peak.peak_mb


def model_memory_mb(forecaster) -> float:
    """Parameter and buffer bytes of the forecaster's torch module, MB."""
    module = forecaster.module
    n = sum(p.numel() * p.element_size() for p in module.parameters())
    n += sum(b.numel() * b.element_size() for b in module.buffers())
    return n / 2**20
