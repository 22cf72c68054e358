"""Numba kernels: the only place with ``@njit``.  They know nothing of files,
projections or the CLI; they move numbers between arrays laid out by the
callers in :mod:`lightprobe.resample`.
"""

import numba as nb


def thread_count() -> int:
    """How many threads numba's parallel kernels, and the renderer's pool of
    serial ones, run on now (``numba.set_num_threads`` sets it)."""
    return nb.get_num_threads()
