"""What a worker process of :func:`profilometry.extract.batch.batch` runs.

The fork server imports this module once (and with it the extractor, not the
HDF5 writer or the driver: the workers' start-up is the cost a short clip
pays) and forks every worker from itself.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os

if "forkserver" in mp.get_all_start_methods():
    from multiprocessing import forkserver

import cv2

from profilometry.extract.extractor import LineExtractor

__all__ = ["frames_of", "init_worker", "work_in_process", "worker_ready", "worker_context", "start_server", "keep_freed_memory"]

#: what the fork server imports before it forks a worker: this module, and with it the extractor
PRELOAD = [__name__]

_WORKER: dict = {}
#: glibc's mallopt parameters
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_freed_memory() -> bool:
    """Keep freed memory in this process's heap instead of handing it back to the system (glibc; False elsewhere).

    A worker receives, decodes and frees buffers of the same large sizes at
    every frame; with glibc's defaults each is mapped afresh, and the page
    faults cost about 15 % of a frame's CPU time (measured: 160 faults per
    frame against 5 with this).  The heap then stays at the few frames'
    working set.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_MMAP_THRESHOLD, 64 << 20)) and bool(mallopt(_M_TRIM_THRESHOLD, 256 << 20))


def frames_of(ex: LineExtractor, group, source: str) -> list:
    """:meth:`LineExtractor.process_frame` on ``[(frame, offset), ...]``."""
    return [ex.process_frame(fr, off, source=source) for fr, off in group]


def init_worker(ex: LineExtractor, source: str) -> None:
    """A worker's initializer: one OpenCV thread, freed memory kept, the extractor it was sent."""
    cv2.setNumThreads(1)
    keep_freed_memory()
    _WORKER["ex"] = ex
    _WORKER["source"] = source


def work_in_process(group) -> list:
    return frames_of(_WORKER["ex"], group, _WORKER["source"])


def worker_ready() -> int:
    return os.getpid()


def worker_context():
    """The multiprocessing context of the worker processes.

    ``forkserver`` where the platform has it: its server imports this module
    once and forks every worker from itself, where ``spawn`` would import it
    again in each worker; plain ``fork`` is avoided (OpenCV's thread pool does
    not survive it).  ``spawn`` elsewhere.
    """
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        return ctx
    return mp.get_context("spawn")


def start_server() -> None:
    """Start the fork server of :func:`worker_context` now (where the platform has one): it imports :data:`PRELOAD`
    in the background, and the workers forked from it later start at once."""
    if worker_context().get_start_method() == "forkserver":
        forkserver.ensure_running()
