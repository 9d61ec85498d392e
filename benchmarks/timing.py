"""What the benchmarks share: the best wall time of a few repeats."""
from __future__ import annotations

import time


def best_time(fn, repeats: int) -> float:
    """Seconds of the fastest of `repeats` calls of fn(): the run least disturbed by other processes."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
