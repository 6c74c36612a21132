"""The numeric core's linear algebra on one BLAS thread.

The problems of the identification are small: tens of geometry parameters, 6 x 6 pose
blocks, some thousand measurement rows. A product or a factorization of that size takes
microseconds on one core, and a threaded BLAS (OpenBLAS splits a product of a few hundred
thousand multiply-adds, or a Cholesky inverse of 40 x 40, over its threads) gains nothing
from more: on a machine whose cores are busy with other work, waking and waiting for its
threads costs many times the work itself. Measured on the replay of a 10-minute recording
of the paper's robot (issue 19, docs/benchmarks.md): an identification job cost about 4 s
of CPU with OpenBLAS's default of one thread per core, 0.2 s on one thread.

:func:`on_one_thread` runs a function with every BLAS the process has loaded (numpy's and
scipy's OpenBLAS) limited to one thread, and gives them back their thread counts after. A
function run so gives the results it gives on one thread (as the tests, the benchmarks
and the node's worker run it). The limit is the process's: two threads of the process in
such functions at once may leave BLAS on one thread after both return, which costs nothing
here.
"""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

import numpy  # noqa: F401  (loads numpy's BLAS before the controller looks for it)
import scipy.linalg  # noqa: F401  (loads scipy's)
from threadpoolctl import ThreadpoolController

Result = TypeVar("Result")


@functools.cache
def _controller() -> ThreadpoolController:
    """The BLAS libraries loaded in this process, found once (it costs milliseconds)."""
    return ThreadpoolController()


def on_one_thread(function: Callable[..., Result]) -> Callable[..., Result]:
    """``function`` run with BLAS on one thread (a decorator; the limit costs some 25 us a call)."""

    @functools.wraps(function)
    def limited(*args, **kwargs) -> Result:
        with _controller().limit(limits=1, user_api="blas"):
            return function(*args, **kwargs)

    return limited
