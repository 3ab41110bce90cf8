"""How many threads BLAS may use in the appliance's processes (the daemon and its workers)."""

from __future__ import annotations

from threadpoolctl import threadpool_limits


def one_blas_thread() -> None:
    """BLAS single-threaded for the whole process: the appliance spreads its work over device
    threads, estimator workers and processes itself, and BLAS threads on top only oversubscribe
    the cores (OpenBLAS's idle threads spin: a third of a core on the built-in site)."""
    threadpool_limits(limits=1, user_api="blas")
