"""The batch driver: any iterable of frames -> one :class:`LineExtractor` per frame -> a sink.

:func:`batch` runs a prepared extractor over frames and hands each frame's
row, in order, to ``output.put(row)`` (:class:`~profilometry.io.profiles.ProfileWriter`
is such a sink; a list's ``append`` wrapped in an object with ``put`` is another).
Frames are read in the calling thread and processed

- ``"serial"``: there, one after the other;
- ``"threads"``: in a small thread pool (OpenCV, NumPy and the JPEG decoder
  release the GIL, the per-profile work does not: about 1.2 of 2 cores);
- ``"processes"``: in worker processes, forked from a server that imported
  the extractor once (:mod:`profilometry.extract._workers`), a few frames per
  task.  The server is started as soon as the source is known
  (:func:`start_workers_early`, by the driver: it imports while the rig is
  read and the first frame prepared), so that its start-up is paid once and
  in parallel; until the workers answer, threads process the first frames,
  then frames go to the workers, and the calling thread takes one itself
  whenever every worker has a task running and one queued.

``"auto"`` takes worker processes for sources of at least
:data:`PROCESS_MIN_FRAMES` frames, threads for shorter (or unknown)
ones and inside a daemonic process (e.g. a Dask worker, which may not start
processes).  Processes beat threads on a short clip too (the per-profile work
holds the GIL: threads reach about 1.2 of 2 cores), and on a machine shared
with other jobs they get a larger share of the cores.  A compressed frame (an MJPG
video's, :attr:`~profilometry.io.sources.Frame.encoded`) is decoded by
whoever processes it, only down to the search band.  A bounded number of
frames is in flight, so memory stays at a few frames whatever the source's
length; an undecodable frame gives a row of NaN.

As in any program using :mod:`multiprocessing` with the ``forkserver`` or
``spawn`` start methods, a script that runs :func:`batch` (or
:func:`~profilometry.extract.driver.extract`) on long sources must keep its
main code under ``if __name__ == "__main__":``; otherwise the workers fail to
start and the frames are processed in threads.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from profilometry.core.errors import ParameterError
from profilometry.core.log import get_logger
from profilometry.extract._workers import frames_of, init_worker, start_server, work_in_process, worker_context, worker_ready
from profilometry.extract.extractor import LineExtractor
from profilometry.io.profiles import ProfileRow
from profilometry.io.sources import Frame

__all__ = ["batch", "TraverseOffsets", "traverse_offsets", "choose_parallel", "start_workers_early", "PROCESS_MIN_FRAMES",
           "PROCESS_BATCH", "PARALLEL"]

logger = get_logger(__name__)

#: sources with at least this many frames are processed in worker processes (true parallelism); shorter ones in threads.
#: The processes start while threads work (from a server started early), so this only keeps a clip of a second or
#: less from starting them for nothing
PROCESS_MIN_FRAMES = 48
#: frames per task handed to a worker process (fewer, larger messages between the processes)
PROCESS_BATCH = 4
#: the ways of running the frames
PARALLEL = ("auto", "serial", "threads", "processes")


def traverse_offsets(indices, traverse: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """y offsets (mm) of frame indices: linear between listed frames, held constant beyond them; 0 without a traverse."""
    idx = np.asarray(indices, dtype=np.float64)
    if traverse is None:
        return np.zeros_like(idx)
    f, o = traverse
    return np.interp(idx, f.astype(np.float64), o)


@dataclass(frozen=True)
class TraverseOffsets:
    """Frame index -> the sheet's y offset (mm) of a traverse ``(frames, offsets)`` (:func:`traverse_offsets`)."""

    frames: np.ndarray
    offsets: np.ndarray

    def __call__(self, index: int) -> float:
        return float(traverse_offsets([index], (self.frames, self.offsets))[0])


def _no_offset(index: int) -> float:
    return 0.0


def _in_daemon_process() -> bool:
    """True inside a daemonic process (e.g. a Dask worker), which may not start processes of its own."""
    return bool(mp.current_process().daemon)


def choose_parallel(parallel: str, workers: int, n_frames: int | None) -> str:
    """How to run ``n_frames`` frames (None: unknown) with ``workers`` workers: ``"serial"``, ``"threads"`` or ``"processes"``."""
    if parallel not in PARALLEL:
        raise ParameterError("parallel", f"must be one of {', '.join(PARALLEL)}, got {parallel!r}")
    if workers < 2 or parallel == "serial":
        return "serial"
    processes_ok = (os.cpu_count() or 1) >= 2 and not _in_daemon_process()
    if parallel == "processes" or (parallel == "auto" and (n_frames or 0) >= PROCESS_MIN_FRAMES):
        return "processes" if processes_ok else "threads"
    return "threads"


# -- the pools: one interface, dispatch(group) -> (Future of the group's results, where it runs) --------------
class _Serial:
    """Frames processed in the calling thread."""

    batch = 1

    def __init__(self, ex: LineExtractor, source: str):
        self.ex, self.source = ex, source

    def run_here(self, group) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(frames_of(self.ex, group, self.source))
        except Exception as exc:  # noqa: BLE001 - raised where the result is collected, in order
            fut.set_exception(exc)
        return fut

    def dispatch(self, group) -> tuple[Future, str]:
        return self.run_here(group), "here"

    def shutdown(self, cancel: bool = False) -> None:
        pass


class _Threads(_Serial):
    """Frames processed in a thread pool; the extractor is shared (its caches are filled idempotently)."""

    def __init__(self, ex: LineExtractor, source: str, workers: int):
        super().__init__(ex, source)
        self._threads = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="extract")

    def dispatch(self, group) -> tuple[Future, str]:
        return self._threads.submit(frames_of, self.ex, group, self.source), "threads"

    def shutdown(self, cancel: bool = False) -> None:
        self._threads.shutdown(wait=True, cancel_futures=cancel)


class _Processes(_Threads):
    """Frames processed in worker processes that start in the background, in threads until they have (module docstring)."""

    def __init__(self, ex: LineExtractor, source: str, workers: int):
        super().__init__(ex, source, workers)
        self.workers = workers
        self._ready = threading.Event()
        self._pool: ProcessPoolExecutor | None = None
        self._error: BaseException | None = None
        self._running: list[Future] = []
        self._t_start = time.perf_counter()
        self._starter = threading.Thread(target=self._start, name="extract-pool-start", daemon=True)
        self._starter.start()

    def _start(self) -> None:
        try:
            pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=worker_context(), initializer=init_worker,
                                       initargs=(self.ex, self.source))
            self._pool = pool
            # each submit starts one worker (and waits for the fork server to have imported the extractor)
            pings = [pool.submit(worker_ready) for _ in range(self.workers)]
            next(iter(pings)).result()
        except BaseException as exc:  # noqa: BLE001 - then the threads do all the work
            self._error = exc
            logger.warning("worker processes did not start (%s); extracting in threads (a script that extracts long sources "
                           "must keep its main code under if __name__ == '__main__':, as any multiprocessing program)", exc)
        finally:
            self._ready.set()
            logger.debug("worker processes ready after %.2f s", time.perf_counter() - self._t_start)

    @property
    def batch(self) -> int:
        return PROCESS_BATCH if self.ready else 1

    @property
    def ready(self) -> bool:
        return self._ready.is_set() and self._error is None

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Wait for the workers to have started (or failed to); whether they did."""
        self._ready.wait(timeout)
        return self.ready

    def _all_busy(self) -> bool:
        """Every worker has a task running and one queued."""
        self._running = [f for f in self._running if not f.done()]
        return len(self._running) >= 2 * self.workers

    def dispatch(self, group) -> tuple[Future, str]:
        """To the worker processes; in the threads while they start; here when every worker is busy."""
        if not self.ready:
            return super().dispatch(group)
        if self._all_busy():
            return self.run_here(group), "here"
        fut = self._pool.submit(work_in_process, group)
        self._running.append(fut)
        return fut, "processes"

    def submit(self, group) -> Future:
        """To the worker processes (started: :meth:`wait_ready`)."""
        return self._pool.submit(work_in_process, group)

    def shutdown(self, cancel: bool = False) -> None:
        super().shutdown(cancel)
        # a clip shorter than the pool's start (or a failure before it) still waits for the workers to have started: a
        # process that ends while they boot leaves them unpickling semaphores that are gone (a traceback on stderr)
        self._starter.join()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=cancel or not self.ready)


def start_workers_early(workers: int, n_frames: int | None, parallel: str = "auto") -> bool:
    """Start the worker processes' server now if :func:`batch` will use them (its imports then overlap the caller's
    preparation); whether it will."""
    if choose_parallel(parallel, int(workers), n_frames) != "processes":
        return False
    try:
        start_server()
    except OSError as exc:  # batch falls back to threads when its pool does not start
        logger.debug("worker server not started early: %s", exc)
    return True


def _open_pool(kind: str, ex: LineExtractor, workers: int, source: str) -> _Serial:
    """The one place pools are made: ``kind`` from :func:`choose_parallel`."""
    if kind == "processes":
        return _Processes(ex, source, workers)
    if kind == "threads":
        return _Threads(ex, source, workers)
    return _Serial(ex, source)


# -- the driver ---------------------------------------------------------------------------
def _as_frame(item, position: int) -> Frame:
    return item if isinstance(item, Frame) else Frame(position, np.asarray(item), f"frame {position}")


def _put_rows(output, ex: LineExtractor, clock, item, failed: list[int]) -> None:
    """Hand one finished task ``(indices, offsets, future)`` to the sink, a row per frame; NaN rows for undecodable frames."""
    indices, offsets, fut = item
    nan = np.full(len(ex.x_grid), np.nan, np.float32)
    for index, off, res in zip(indices, offsets, fut.result()):
        if res is None:
            failed.append(index)
            output.put(ProfileRow(clock(index), nan, ex.sheet_y(off), nan))
        else:
            h, a, y, h_std_stat, h_std_sys = res
            output.put(ProfileRow(clock(index), h, y, a, h_std_stat, h_std_sys))


def _keep_finished(pending: deque, output, ex: LineExtractor, clock, failed: list[int]) -> None:
    """After a failure: the tasks in flight, in order up to the first one that fails, to the sink (kept for a resume)."""
    while pending:
        item = pending.popleft()
        fut = item[2]
        if fut.cancelled() or fut.exception() is not None:  # waits for the task to finish
            return
        _put_rows(output, ex, clock, item, failed)


def batch(frames: Iterable, extractor: LineExtractor, output, *, clock: Callable[[int], float] | None = None,
          offsets: Callable[[int], float] | None = None, workers: int = 2, parallel: str = "auto", n_frames: int | None = None,
          source: str = "") -> list[int]:
    """Extract every frame of ``frames`` with ``extractor`` and ``output.put(row)`` each one's row, in order.

    Parameters
    ----------
    frames : iterable of Frame or of ndarray (H, W, 3)
        The frames (arrays are numbered from 0); a frame with ``image=None``
        and no ``encoded`` bytes (or bytes that do not decode) is undecodable.
    extractor : LineExtractor
        Prepared (:meth:`LineExtractor.prepare`): processes copy it as it is.
    output : object with ``put(ProfileRow)``
        The sink, e.g. :class:`~profilometry.io.profiles.ProfileWriter`.
    clock : callable, optional
        Frame index -> time (s) (:class:`~profilometry.io.frames.FrameClock`); default: the index.
    offsets : callable, optional
        Frame index -> the sheet's traverse offset along y (mm) (:class:`TraverseOffsets`); default 0.
    workers : int
        Workers processing frames (threads or processes).
    parallel : {"auto", "serial", "threads", "processes"}
        How (see the module docstring).
    n_frames : int, optional
        Number of frames expected, for ``"auto"``.
    source : str
        The frames' source, for messages.

    Returns
    -------
    list of int
        Indices of the undecodable frames (stored as rows of NaN).

    Raises
    ------
    InputError
        A frame whose size is not the rig's; the rows before it have been put.
    """
    clock = clock if clock is not None else float
    offsets = offsets if offsets is not None else _no_offset
    kind = choose_parallel(parallel, int(workers), n_frames)
    logger.debug("extract: %s frames of %s, %s (%d workers)", "?" if n_frames is None else n_frames, source, kind, workers)
    cv_threads = cv2.getNumThreads()
    if kind != "serial":
        cv2.setNumThreads(1)  # our workers run the frames in parallel: OpenCV's own threads would only compete with them
    pool = _open_pool(kind, extractor, int(workers), source)
    in_flight = 4 * max(1, int(workers)) + 2  # tasks queued, being processed or done but not yet in order
    pending: deque = deque()
    group: list = []
    failed: list[int] = []
    counts: dict = {}  # frames processed where
    ok = False
    try:
        for position, item in enumerate(frames):
            fr = _as_frame(item, position)
            group.append((fr, offsets(fr.index)))
            if len(group) >= pool.batch:
                _dispatch(pool, group, pending, counts)
                group = []
            while pending and (pending[0][2].done() or len(pending) > in_flight):
                _put_rows(output, extractor, clock, pending.popleft(), failed)
        if group:
            _dispatch(pool, group, pending, counts)
        while pending:
            _put_rows(output, extractor, clock, pending.popleft(), failed)
        ok = True
    finally:
        cv2.setNumThreads(cv_threads)
        if not ok:
            try:
                _keep_finished(pending, output, extractor, clock, failed)
            finally:
                pool.shutdown(cancel=True)
        else:
            pool.shutdown()
    logger.debug("extract: frames processed %s", ", ".join(f"{n} {'in the calling thread' if k == 'here' else 'by ' + k}"
                                                          for k, n in counts.items()))
    _report_failed(failed, source)
    return failed


def _dispatch(pool: _Serial, group: list, pending: deque, counts: dict) -> None:
    """Hand a group of ``(frame, offset)`` to the pool (which may run it here); its task joins the queue of results in order."""
    fut, where = pool.dispatch(group)
    counts[where] = counts.get(where, 0) + len(group)
    pending.append(([f.index for f, _ in group], [o for _, o in group], fut))


def _report_failed(failed: list[int], source: str, *, most: int = 10) -> None:
    for i in failed[:most]:
        logger.warning("frame %d of %s could not be decoded (stored as NaN)", i, source or "the frames")
    if len(failed) > most:
        logger.warning("%d more frames of %s could not be decoded (stored as NaN)", len(failed) - most, source or "the frames")
