"""The machine a benchmark ran on: CPU model, cores, load and the library versions.

Timings mean little without it: :func:`machine_info` goes into every ``stairclimb bench``
JSON (``machine``, and ``machine_after`` for the load at the end).
"""

from __future__ import annotations

import importlib.metadata
import os
import platform


def machine_info() -> dict:
    """CPU model, core count, load and the versions the numbers depend on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass

    def version(dist: str) -> str | None:
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            return None

    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_avg_1_5_15": [round(x, 2) for x in load] if load else None,
        "python": platform.python_version(),
        "numpy": version("numpy"),
        "scipy": version("scipy"),
        "opencv": version("opencv-python-headless"),
        "mujoco": version("mujoco"),
        "open3d": version("open3d"),
        "platform": platform.platform(),
    }


__all__ = ["machine_info"]
