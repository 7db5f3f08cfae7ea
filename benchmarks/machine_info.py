"""What every benchmark prints first: the machine it ran on (medians and side-by-side ratios, with the machine)."""

from __future__ import annotations

import os
import platform


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo, or what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_description() -> str:
    """One line: CPU, core count, Python and the load average (other jobs slow every number)."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{platform.node()}: {cpu_name()}, {os.cpu_count()} logical CPUs, "
            f"Python {platform.python_version()}, load average {load:.2f}")
