"""The one loop over robots for the laws' one-robot kernels (``*_at``), outside compiled code.

The paper controller's per-period kernel (paper.py) calls each law's kernel robot by robot in
compiled code; everything else that wants a law on arrays over robots (tests, studies) calls
:func:`per_robot` with that same kernel, so each law is written once.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def per_robot(kernel: Callable, *rows, shared: tuple = (), p=None):
    """``kernel(*(row[r] for row in rows), *shared, p)`` for every robot r, the outputs stacked.

    ``rows``: per-robot inputs, each (R, ...) (indexed by robot on its first axis) or a scalar
    (the same for every robot); ``shared``: arguments every robot gets as they are (a matrix,
    the other robots' positions); ``p``: the parameter set, last (omitted when None). Returns
    an (R, ...) array, or a tuple of them when the kernel returns a tuple. Rows of different
    lengths raise ValueError (a compiled kernel does not check bounds)."""
    arrays = [np.asarray(x) for x in rows]
    lengths = {a.shape[0] for a in arrays if a.ndim}
    if len(lengths) > 1:
        raise ValueError(f"per-robot inputs of different lengths {sorted(lengths)}")
    n = lengths.pop() if lengths else 1
    arrays = [a if a.ndim else np.broadcast_to(a, (n,)) for a in arrays]
    tail = (*shared, p) if p is not None else tuple(shared)
    outs = [kernel(*(a[r] for a in arrays), *tail) for r in range(n)]
    if outs and isinstance(outs[0], tuple):
        return tuple(np.array(col) for col in zip(*outs))
    return np.array(outs)
