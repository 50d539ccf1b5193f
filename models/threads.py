"""Thread count of the forecasters' maths, torch-free."""

from __future__ import annotations

import sys


def set_threads(n: int) -> None:
    """Use ``n`` threads for the forecasters' maths: NumPy's BLAS (OpenBLAS would otherwise
    start one busy-waiting thread per core for the TFT engine's larger products) and torch's
    intra-op pool where torch is loaded (training, the study; never imported for it). The live
    monitor, the demo, replay and the benchmarks call it with 1."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=max(1, n), user_api="blas")
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(max(1, n))
