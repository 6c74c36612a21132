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

threadpoolctl is imported at the first limited call (the node process, whose identifications
run in a child started with one BLAS thread, never needs it). Where it is missing, or finds no
BLAS it can limit (versions before 3.5 do not know the OpenBLAS numpy 2 ships), the function
runs on BLAS's own threads, as fast as the machine lets it, with one warning saying so.
"""

from __future__ import annotations

import contextlib
import functools
import warnings
from typing import Callable, ContextManager, TypeVar

Result = TypeVar("Result")


@functools.cache
def _controller():
    """The BLAS libraries loaded in this process, found once (it costs milliseconds); None where
    threadpoolctl is missing or finds none (warned once)."""
    import numpy  # noqa: F401  (loads numpy's BLAS before the controller looks for it)
    import scipy.linalg  # noqa: F401  (and scipy's)

    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        warnings.warn(
            "threadpoolctl is not installed (pip install 'threadpoolctl>=3.5'): the identification's BLAS keeps its "
            "threads, many times slower on a busy machine",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    controller = ThreadpoolController()
    if not controller.select(user_api="blas").lib_controllers:
        warnings.warn(
            "threadpoolctl finds no BLAS to limit (version 3.5 or later knows numpy's): the identification's BLAS "
            "keeps its threads",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    return controller


def _one_thread() -> ContextManager:
    """BLAS on one thread while inside (nothing where it cannot be limited)."""
    controller = _controller()
    return contextlib.nullcontext() if controller is None else controller.limit(limits=1, user_api="blas")


def on_one_thread(function: Callable[..., Result]) -> Callable[..., Result]:
    """``function`` run with BLAS on one thread (a decorator; the limit costs some 25 us a call)."""

    @functools.wraps(function)
    def limited(*args, **kwargs) -> Result:
        with _one_thread():
            return function(*args, **kwargs)

    return limited
