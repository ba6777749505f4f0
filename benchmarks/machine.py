"""One line saying which machine a figure came from (for every RESULTS.md section)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def describe() -> str:
    cpu = platform.processor() or platform.machine()
    info = Path("/proc/cpuinfo")
    if info.exists():
        cpu = next(
            (line.split(":", 1)[1].strip() for line in info.read_text().splitlines() if line.startswith("model name")),
            cpu,
        )
    parts = [f"{os.cpu_count()} CPUs ({cpu}, {platform.machine()})", f"Python {platform.python_version()}"]
    try:
        import numpy

        parts.append(f"numpy {numpy.__version__}")
    except ImportError:
        pass
    try:
        from importlib.metadata import version

        parts.append(f"numba {version('numba')}")
    except Exception:
        parts.append("no numba")
    try:
        load = os.getloadavg()[0]
        parts.append(f"load average {load:.1f} when it finished (the machine is shared)")
    except OSError:
        pass
    return ", ".join(parts)
