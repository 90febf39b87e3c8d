"""What the benchmarks print about the machine, so figures from different machines can be read
side by side.

The development machines seen so far differed by 2x in these benchmarks and by 5x in per-call
cost, under the same model name ("Intel Xeon Processor", a VM). The two probes below put a
number on that: a Python loop (interpreter speed) and one multiplication that records a
gradient (the fixed cost of one small torch operation, which dominates updates of these tiny
networks). Compare a benchmark's figures across machines only together with these.

    python benchmarks/machine_info.py    # that line alone, on one torch thread as the benchmarks
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import torch


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def python_loop_ms(iterations: int = 3_000_000, repeats: int = 5) -> float:
    """Median wall time of a bare ``for`` loop adding integers, in milliseconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        total = 0
        for i in range(iterations):
            total += i
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def grad_op_us(calls: int = 20_000, repeats: int = 5) -> float:
    """Median cost of one ``a * b`` on 4-element tensors that require grad, in microseconds."""
    a, b = torch.rand(4, requires_grad=True), torch.rand(4, requires_grad=True)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            a * b
        times.append((time.perf_counter() - start) / calls)
    return 1e6 * statistics.median(times)


def load_average() -> str:
    """The 1, 5 and 15-minute load averages, as the benchmarks print them."""
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def describe_machine() -> str:
    """One line: CPU, cores, torch version and threads, load average, and the two probes."""
    return (
        f"machine: {cpu_model()}, {os.cpu_count()} cores, torch {torch.__version__} with "
        f"{torch.get_num_threads()} thread(s), load average {load_average()}; "
        f"3M-iteration Python loop {python_loop_ms():.0f} ms, "
        f"grad-recording multiply {grad_op_us():.1f} us"
    )


if __name__ == "__main__":
    argparse.ArgumentParser(
        description="Print the machine line the benchmarks start with."
    ).parse_args()
    torch.set_num_threads(1)
    print(describe_machine())
