"""Progress bar for long runs: simulated time and the real-time factor (tqdm).

Shown only on a terminal, only when not quiet, and only once a run has lasted a second.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator


@contextlib.contextmanager
def progress_bar(duration: float, *, enabled: bool = True) -> Iterator[Callable[[float, float], None] | None]:
    """Yield a ``progress(t, wall_s)`` callback for :func:`snake_mj.simulation.runner.simulate`, or None."""
    if not (enabled and sys.stderr.isatty()):
        yield None
        return
    from tqdm import tqdm
    bar = tqdm(total=round(duration, 3), unit="sim s", delay=1.0, leave=False,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}{postfix}]")

    def progress(t: float, wall: float) -> None:
        bar.update(t - bar.n)
        if wall > 0:
            bar.set_postfix_str(f"x{t / wall:.1f} real time", refresh=False)

    try:
        yield progress
    finally:
        bar.close()
