"""BLAS threading for the env's hot path."""

from __future__ import annotations


def single_thread_blas() -> None:
    """Run BLAS on one thread for the rest of the process.

    The env's matrices are small: threaded BLAS only fights torch and the other envs for
    the cores (steps 2-40x slower when they collide on a 2-core machine).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
