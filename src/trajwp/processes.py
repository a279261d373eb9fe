"""Worker processes that die with the process that started them.

A ``kill -9`` of ``trajwp eval nav --workers 2`` (or ``collect``, ``dataset generate``, ``train ten``)
gives its pool no chance to shut down, and a ``ProcessPoolExecutor`` worker would go on running, and
writing, for as long as its current task lasts. Every pool here is made by :func:`worker_pool`, whose
workers ask the kernel for ``SIGKILL`` when their parent dies (Linux's ``PR_SET_PDEATHSIG``) and, where
that is not available, watch their parent id from a daemon thread.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

logger = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1
PARENT_POLL_S = 0.5


def die_with_parent(parent_pid: int) -> None:
    """Make this process end when ``parent_pid`` (its parent) does: at once on Linux, within
    :data:`PARENT_POLL_S` elsewhere."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            logger.debug("prctl(PR_SET_PDEATHSIG) unavailable; watching the parent instead")
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="trajwp-parent-watch", daemon=True).start()


def _start_worker(parent_pid: int, initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    die_with_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)


def worker_pool(
    workers: int,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
    start_method: str = "spawn",
) -> ProcessPoolExecutor:
    """A process pool of ``workers`` processes that die with this one.

    Args:
        initializer, initargs: run in each worker after it is tied to its parent.
        start_method: "spawn" (the default: a parent that already ran torch deadlocks forked workers) or
            "fork" (faster to start, for pure-numpy work).
    """
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context(start_method),
        initializer=_start_worker,
        initargs=(os.getpid(), initializer, initargs),
    )
