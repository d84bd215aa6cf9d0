"""How fast this machine does the planner's arithmetic while a run is going, stamped on every eval record.

Planning seconds compare only between runs made at the same machine speed. On these shared 2-core machines the
hypervisor can take a third of the CPU time ("steal"). One measurement of a predictor-sized matrix product
one thread, at 89 GFLOP/s alone but 49 GFLOP/s in each of two processes side by side. Each of those processes
would be planning at about half the usual speed. So each eval worker times that product when it starts, next to
the other workers doing the same. It also reads, from /proc/stat, the share of the CPU time the host took away
meanwhile. Steal comes and goes within a run (0 to 22 % in consecutive 10-second windows on one host), so the
runner also records each episode's steal share. A plan_s figure can then be read against the speed it was
measured at.
"""

from __future__ import annotations

import time
from pathlib import Path

BATCH, WIDTH = 500, 512  # the refinement's candidates x the predictor's hidden width (world_model/predictor.py)
PROC_STAT = Path("/proc/stat")


def cpu_jiffies(stat: Path = PROC_STAT) -> tuple[int, int] | None:
    """(all, steal) CPU time in jiffies summed over the cores since boot; None where /proc/stat is missing (not
    Linux) or has no steal column."""
    try:
        fields = stat.read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    values = [int(v) for v in fields[1:]]
    return sum(values[:8]), values[7]  # user nice system idle iowait irq softirq steal (guest is inside user)


def steal_share(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """The share of the CPU time between two cpu_jiffies readings that the host took (steal / all)."""
    if before is None or after is None or after[0] <= before[0]:
        return None
    return round((after[1] - before[1]) / (after[0] - before[0]), 3)


def measure_speed(seconds: float = 0.5) -> dict:
    """GFLOP/s of a (500 x 512) @ (512 x 512) product on the current torch threads for about `seconds`, and the
    machine's steal share meanwhile. Eval workers run one thread each, as they plan."""
    import torch  # here, so that the runner reads /proc/stat without importing torch

    generator = torch.Generator().manual_seed(0)
    x = torch.randn(BATCH, WIDTH, generator=generator)
    w = torch.randn(WIDTH, WIDTH, generator=generator)
    for _ in range(10):  # warm-up: allocation, kernel choice
        x @ w
    before, start, calls = cpu_jiffies(), time.perf_counter(), 0
    while (elapsed := time.perf_counter() - start) < seconds or calls < 10:
        for _ in range(10):
            x @ w
        calls += 10
    flops = 2 * BATCH * WIDTH * WIDTH * calls
    return {"gflops": round(flops / elapsed / 1e9, 1), "steal": steal_share(before, cpu_jiffies()),
            "threads": torch.get_num_threads()}
