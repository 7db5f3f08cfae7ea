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
