"""Process pools whose workers end when their parent dies (a SIGKILLed campaign leaves nothing behind).

A pool worker normally outlives a parent killed with SIGKILL: it waits on its call queue forever.
:func:`die_with_parent`, the pool initializer, asks Linux to send the worker SIGKILL when its parent
exits (``prctl(PR_SET_PDEATHSIG)``) and, on every platform, starts a daemon thread that ends the
worker once its parent process id changes (re-parented to init or a subreaper).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

PR_SET_PDEATHSIG = 1
WATCH_PERIOD_S = 0.5


def die_with_parent(parent_pid: int) -> None:
    """Pool initializer: this process ends when the process ``parent_pid`` dies."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the watchdog below still works
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch, args=(parent_pid,), name="wipmpc-parent-watch", daemon=True).start()


def _watch(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(WATCH_PERIOD_S)
    os._exit(1)


def process_pool(max_workers: int) -> ProcessPoolExecutor:
    """A spawn-context pool (workers start clean) whose workers die with this process."""
    return ProcessPoolExecutor(
        max_workers=max_workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=die_with_parent,
        initargs=(os.getpid(),),
    )


def stop_pool(pool: ProcessPoolExecutor, timeout_s: float = 5.0) -> None:
    """Ends ``pool`` now: queued calls cancelled, its workers terminated (the runs in progress are lost).

    ``shutdown(wait=True)`` after a Ctrl-C waited for each worker's run to end, and could hang for
    good when the interrupt had reached a worker too (its result pipe left half-read); the workers
    are this process's only multiprocessing children.
    """
    workers = multiprocessing.active_children()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in workers:
        process.terminate()
    for process in workers:
        process.join(timeout_s)
        if process.is_alive():
            process.kill()
