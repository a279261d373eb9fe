"""Worker processes that die with the process that started them.

A ``kill -9`` of ``trajwp eval nav --workers 2`` (or ``collect``, ``dataset generate``, ``train ten``)
gives its pool no chance to shut down, and a ``ProcessPoolExecutor`` worker would go on running, and
writing, for as long as its current task lasts. Every pool here is made by :func:`worker_pool`, whose
workers ask the kernel for ``SIGKILL`` when their parent dies (Linux's ``PR_SET_PDEATHSIG``) and, where
that is not available, watch their parent id from a daemon thread. Processes that are not our children
(Ray's node processes, started by ``ray.init``) are handed to :func:`reaped_if_killed`, a small watchdog
process that kills them if this one dies without saying goodbye.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from pathlib import Path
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


def _start_worker(parent_pid: int, initializer_payload: bytes) -> None:
    """A worker's first act: tie it to its parent, then unpickle and run the pool's initializer.

    The initializer and its arguments travel as pickled bytes so that the spawned interpreter imports
    nothing heavy (torch, the navigator's modules) before :func:`die_with_parent`: unpickling a function
    imports its module, which takes seconds on a busy machine, and a parent killed meanwhile would leave
    the worker running until that import ends."""
    die_with_parent(parent_pid)
    initializer, initargs = pickle.loads(initializer_payload)
    if initializer is not None:
        initializer(*initargs)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate a pool's workers and wait for the pool to wind down, abandoning the tasks they run: the
    pool's own exit would wait for each of them to end (minutes, for a navigator on CPU)."""
    for _ in range(3):  # the pool may be replacing a worker while its table is copied
        try:
            processes = list((getattr(pool, "_processes", None) or {}).values())
            break
        except RuntimeError:
            processes = []
    for process in processes:
        if process.is_alive():
            process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


class _WorkerPool(ProcessPoolExecutor):
    """A process pool whose ``with`` block, left by an exception (an error, an interrupt, a SIGTERM
    raised by :func:`ends_on_sigterm`, a reader that stopped), terminates its workers at once instead of
    waiting for their tasks."""

    def __exit__(self, kind, value, traceback):
        if kind is not None:
            _terminate_workers(self)
            return False
        return super().__exit__(kind, value, traceback)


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
    return _WorkerPool(
        max_workers=workers,
        mp_context=multiprocessing.get_context(start_method),
        initializer=_start_worker,
        initargs=(os.getpid(), pickle.dumps((initializer, initargs))),
    )


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread by :func:`ends_on_sigterm`'s handler."""


@contextmanager
def ends_on_sigterm() -> Iterator[None]:
    """A SIGTERM in the block (where it has its default action) is raised as :class:`_Terminated` in the
    main thread, so that a :func:`worker_pool` block takes its pool down in order (the workers terminated, the
    queues' semaphores released) before the process ends as SIGTERM ends one. Without this, the workers
    died by ``SIGKILL`` with their parent and the resource tracker warned of leaked semaphores."""
    main = threading.current_thread() is threading.main_thread()
    if not main or signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None):
        yield
        return
    owner = os.getpid()

    def on_sigterm(signum: int, frame: Any) -> None:
        if os.getpid() != owner:  # a forked child, which inherited the handler: end as SIGTERM ends one
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        signal.signal(signum, signal.SIG_IGN)  # one is enough: the shutdown is not interrupted again
        raise _Terminated

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    except _Terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        raise
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def descendant_pids(pid: int | None = None) -> list[int]:
    """Every living process below ``pid`` (default: this one), read from Linux's ``/proc``; [] elsewhere."""
    root = os.getpid() if pid is None else pid
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] != "Z":
            parents.setdefault(int(fields[1]), []).append(int(entry.name))
    found, frontier = [], [root]
    while frontier:
        children = parents.get(frontier.pop(), [])
        found += children
        frontier += children
    return sorted(found)


_WATCHDOG = """
import os, signal, sys
pids = set()
for line in sys.stdin:  # a line of pids to watch at a time, until the goodbye
    if line.strip() == "done":
        sys.exit(0)
    pids.update(int(p) for p in line.split())
for pid in pids:  # end of input without goodbye: the parent died
    try:
        os.kill(pid, signal.SIGKILL)
    except OSError:
        pass
"""


@contextmanager
def reaped_if_killed() -> Iterator[Callable[[list[int]], None]]:
    """A watchdog process for the block: the function it yields adds pids to kill should this process
    die (even by ``kill -9``) inside the block; on a normal exit they are left to their own shutdown.
    Processes that start late (a Ray node's agents) are added as they appear."""
    watchdog = subprocess.Popen([sys.executable, "-c", _WATCHDOG], stdin=subprocess.PIPE, text=True)
    assert watchdog.stdin is not None
    stdin, watched = watchdog.stdin, {watchdog.pid}

    def watch(pids: list[int]) -> None:
        new = [pid for pid in pids if pid not in watched]
        if new:
            watched.update(new)
            stdin.write(" ".join(map(str, new)) + "\n")
            stdin.flush()

    try:
        yield watch
    finally:
        stdin.write("done\n")
        stdin.close()
        watchdog.wait()


RAY_WATCH_S = 1.0  # how often a local Ray node's processes are looked up for the watchdog


def ray_tasks(
    function: Callable[..., Any], jobs: list[tuple[Any, ...]], workers: int, what: str = "--ray"
) -> Iterator[Any]:
    """``function(*job)`` for every job as a Ray task (one CPU each), results in the order they finish.

    Uses Ray as it is where it is already initialised; else joins the cluster ``$RAY_ADDRESS`` names
    (a ``ray start --head`` on the cluster), else starts a local one of ``workers`` CPUs whose node
    processes die with this one (:func:`reaped_if_killed`).

    Raises:
        TrajwpError: Ray is not installed (``what`` names the option that asked for it).
    """
    from trajwp.errors import TrajwpError

    try:
        import ray
    except ImportError as exc:
        raise TrajwpError(f"{what} needs Ray: pip install 'trajwp[ray]'") from exc
    started = not ray.is_initialized()
    address = os.environ.get("RAY_ADDRESS")
    local = started and not address
    before = set(descendant_pids())
    if local:  # a local cluster: its node processes go down with this one, however it ends
        ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING)
    elif started:
        ray.init(address=address, logging_level=logging.WARNING)
    try:
        with reaped_if_killed() as watch:
            task = ray.remote(num_cpus=1)(function)
            pending = [task.remote(*job) for job in jobs]
            while pending:
                if local:  # the node's processes, those that started late included
                    watch([pid for pid in descendant_pids() if pid not in before])
                done, pending = ray.wait(pending, num_returns=1, timeout=RAY_WATCH_S)
                for ref in done:
                    yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()
