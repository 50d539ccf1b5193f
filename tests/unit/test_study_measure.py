"""RQ4 measurements: peak inference memory sees a large allocation; latency times predict."""

import time

import numpy as np
import pytest
import torch

from study.measure import PeakRSS, latency_ms, measured, model_memory_mb


def test_peak_rss_sees_an_allocation_made_and_freed_inside():
    # Synchronised on the sampler, not a sleep: on a loaded machine its thread may not run for
    # a while; the block lives until two samples have been taken after it was touched. The
    # block is a fresh anonymous mapping, so its pages are new to the RSS (heap memory that an
    # earlier test freed may still be resident, and a malloc'd block could reuse it).
    import mmap

    with PeakRSS() as peak:
        block = mmap.mmap(-1, 64 * 2**20)
        np.frombuffer(block, dtype=np.uint8)[:] = 1  # 64 MB, every page touched
        seen = peak.samples
        deadline = time.monotonic() + 30.0
        while peak.samples < seen + 2 and time.monotonic() < deadline:
            time.sleep(0.005)
        block.close()
    assert peak.samples >= seen + 2, "the sampler never ran"
    assert peak.peak_mb >= 48


class _Slow:
    def __init__(self, seconds):
        self.seconds = seconds
        self.module = torch.nn.Linear(10, 5)  # 55 float32 parameters
        self.calls = 0

    def predict(self, window):
        self.calls += 1
        time.sleep(self.seconds)
        return np.zeros((3, 7))

    def predict_batch(self, batch):
        return np.zeros((len(batch.y_past), 3, 7))


class _Windows:
    def __init__(self, n):
        self.y_past = np.zeros((n, 9))
        self.past_real = np.zeros((n, 9, 2))
        self.static_cat = np.zeros((n, 2), np.int64)
        self.static_real = np.zeros((n, 2))

    def __len__(self):
        return len(self.y_past)


def test_latency_is_the_time_of_one_predict_call_after_warm_up():
    fc = _Slow(0.004)
    mean, p99 = latency_ms(fc, _Windows(20), 10)
    assert fc.calls == 5 + 10
    assert 3.5 <= mean <= p99 < 200


def test_model_memory_counts_parameter_bytes_and_cpu_peak_is_reported():
    fc = _Slow(0.0)
    assert model_memory_mb(fc) == pytest.approx(55 * 4 / 2**20)
    pred, peak = measured(fc, lambda: fc.predict_batch(_Windows(4)))
    assert pred.shape == (4, 3, 7) and peak >= 0.0
