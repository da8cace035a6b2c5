"""What the benchmark scripts share: the machine's load, printed beside every timing."""

from __future__ import annotations

from pathlib import Path


def load_average() -> str:
    """The 1, 5 and 15 minute load averages of /proc/loadavg, or "n/a"."""
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"
