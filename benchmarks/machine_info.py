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


def disk_description(path) -> str:
    """One line: the device, mount point and file system that hold ``path``, and the space free
    there (from /proc/mounts; on other systems only the free space)."""
    import shutil
    from pathlib import Path

    path = Path(path).resolve()
    free = shutil.disk_usage(path).free / 2**30
    best = None
    try:
        with open("/proc/mounts") as f:
            for line in f:
                device, mount, fs = line.split()[:3]
                if (path == Path(mount) or Path(mount) in path.parents) and (best is None or len(mount) > len(best[1])):
                    best = (device, mount, fs)
    except OSError:
        pass
    where = f"{best[0]} mounted at {best[1]} ({best[2]})" if best else "its disk"
    return f"{path}: on {where}, {free:.0f} GiB free"


def cpu_times() -> list[int] | None:
    """The machine's CPU time counters (the ``cpu`` line of /proc/stat: user, nice, system, idle,
    iowait, irq, softirq, steal, ...), or None where there is no /proc/stat."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    return [int(x) for x in fields[1:9]] if fields and fields[0] == "cpu" and len(fields) >= 9 else None


def steal_description(before: list[int] | None, after: list[int] | None = None) -> str:
    """One line: the share of CPU time the hypervisor gave to other machines ("steal") and the share
    left idle since ``before`` (:func:`cpu_times`). On a shared virtual machine a high steal share
    slows every number down though the load is low."""
    after = cpu_times() if after is None else after
    if before is None or after is None:
        return "CPU steal: not known here (no /proc/stat)"
    delta = [b - a for a, b in zip(before, after)]
    total = sum(delta)
    if total <= 0:
        return "CPU steal: no time elapsed"
    return f"CPU steal {100 * delta[7] / total:.1f} %, idle {100 * delta[3] / total:.1f} % of the CPU time since the start"
