"""The lossless writers of a recording, and the sink that feeds them from the capture loop.

:class:`PngWriter` (frames as ``frames/000000.png ...``, each renamed into
place once written) and :class:`Ffv1Writer` (one FFV1 video,
``video.mkv``) store frames; :func:`open_writer` picks one (PNG when FFV1 is
not available).  :class:`WriterSink` is the sink of the capture loop
(:func:`profilometry.acquire.recorder.record`): ``put(index, frame, row)``
hands a frame to a writer thread behind a bounded queue, and its row reaches
``frames.csv`` only once the frame is stored.
"""

from __future__ import annotations

import contextlib
import errno
import os
import queue
import threading
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from profilometry.acquire.timestamps import FrameLog
from profilometry.core.errors import InputError, ParameterError
from profilometry.core.log import get_logger

__all__ = ["FORMATS", "WriterUnavailable", "PngWriter", "Ffv1Writer", "open_writer", "WriterSink", "describe_write_error"]

logger = get_logger(__name__)

#: the lossless formats of a recording
FORMATS = ("png", "ffv1")


class WriterUnavailable(RuntimeError):
    """The requested video writer cannot be opened here (e.g. no FFV1 encoder)."""


def _check_frame(frame) -> np.ndarray:
    a = np.asarray(frame)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3)):
        raise ParameterError("frame", f"expected uint8 (H, W) or (H, W, 3), got {a.dtype} {a.shape}")
    return a


class PngWriter:
    """Frames as ``folder/000000.png ...``, each written to a temporary name and renamed.

    Parameters
    ----------
    folder : path-like
        Created if missing.
    compression : int
        PNG compression level 0-9 (lossless at every level; 1 is fast).
    """

    kind = "png"

    def __init__(self, folder: str | os.PathLike, *, compression: int = 1):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.params = [int(cv2.IMWRITE_PNG_COMPRESSION), int(compression)]

    def path_of(self, index: int) -> Path:
        return self.folder / f"{int(index):06d}.png"

    def write(self, index: int, frame: np.ndarray) -> None:
        """Encode and store frame ``index``; OSError (e.g. disk full) leaves no partial file."""
        ok, buf = cv2.imencode(".png", _check_frame(frame), self.params)
        if not ok:  # pragma: no cover - cv2 encodes any uint8 image
            raise RuntimeError("PNG encoding failed")
        final = self.path_of(index)
        tmp = final.with_name(f".{final.name}.part")
        try:
            with open(tmp, "wb") as fh:
                fh.write(buf.tobytes())
            os.replace(tmp, final)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise

    def close(self) -> None:
        pass


class Ffv1Writer:
    """Frames into one lossless FFV1 video in a Matroska file (``cv2.VideoWriter``).

    Parameters
    ----------
    path : path-like
        The ``.mkv`` file.
    fps : float
        Frame rate written into the stream.
    size : tuple of int
        ``(width, height)`` in pixels.
    is_color : bool
        Colour (BGR) or grey frames.

    Raises
    ------
    WriterUnavailable
        If OpenCV cannot open an FFV1 writer (no FFmpeg backend or encoder).
    """

    kind = "ffv1"

    def __init__(self, path: str | os.PathLike, *, fps: float, size: tuple[int, int], is_color: bool = True):
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self.is_color = bool(is_color)
        self._vw = None
        try:
            # every frame a key frame (GOP 1, 0.7 % larger on the sample): a damaged frame loses itself only, not the
            # frames up to the next key frame that FFV1 would otherwise code from its state
            params = [cv2.VIDEOWRITER_PROP_IS_COLOR, int(self.is_color), cv2.VIDEOWRITER_PROP_GOP_SIZE, 1]
            vw = cv2.VideoWriter(str(self.path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), float(fps), self.size, params)
        except cv2.error as exc:  # pragma: no cover - depends on the OpenCV build
            raise WriterUnavailable(f"cannot open an FFV1 writer ({exc})") from None
        if not vw.isOpened():
            with contextlib.suppress(OSError):
                self.path.unlink()
            raise WriterUnavailable("OpenCV cannot open an FFV1 video writer here (no FFmpeg backend or FFV1 encoder)")
        self._vw = vw

    def write(self, index: int, frame: np.ndarray) -> None:
        a = _check_frame(frame)
        if (a.shape[1], a.shape[0]) != self.size:
            raise InputError(f"frame {index}: size {a.shape[1]}x{a.shape[0]} differs from the video's {self.size[0]}x{self.size[1]}")
        if self.is_color and a.ndim == 2:
            a = cv2.cvtColor(a, cv2.COLOR_GRAY2BGR)
        elif not self.is_color and a.ndim == 3:
            a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
        self._vw.write(a)

    def close(self) -> None:
        if self._vw is not None:
            self._vw.release()
            self._vw = None


def open_writer(run_dir: str | os.PathLike, fmt: str, *, fps: float, size: tuple[int, int], is_color: bool = True,
                warn: Callable[[str], None] | None = None):
    """Open the lossless writer of a recording; returns ``(writer, source)``.

    ``fmt`` is ``"png"`` (``RUN_DIR/frames/``) or ``"ffv1"`` (``RUN_DIR/video.mkv``).
    If FFV1 is not available the writer falls back to PNG frames and says so
    through ``warn`` (default: this module's logger).  ``source`` is the path
    of the frames relative to RUN_DIR.
    """
    run_dir = Path(run_dir)
    if fmt not in FORMATS:
        raise ParameterError("fmt", f"must be png or ffv1, got {fmt!r}")
    run_dir.mkdir(parents=True, exist_ok=True)
    if fmt == "ffv1":
        try:
            return Ffv1Writer(run_dir / "video.mkv", fps=fps, size=size, is_color=is_color), "video.mkv"
        except WriterUnavailable as exc:
            (warn or logger.warning)(f"FFV1: {exc}; writing PNG frames to {run_dir / 'frames'} instead")
    return PngWriter(run_dir / "frames"), "frames"


class WriterSink:
    """The writer and the frames log in a background thread, behind a bounded queue.

    ``put`` blocks when the queue is full (the camera then drops frames, which the
    timestamps show; a warning says once that the disk cannot keep up), or with
    ``block=False`` returns False at once (the caller drops the frame), and raises
    the writer's error once it has failed.  A frame's row reaches ``frames.csv``
    only after the frame is stored.  (OpenCV's encoders release the GIL, so the
    writer thread encodes while the capture loop grabs.)
    """

    def __init__(self, writer, log: FrameLog, maxsize: int):
        """``writer`` has ``write(index, frame)`` and ``close()``; ``maxsize`` frames may wait (at least 1)."""
        self.writer = writer
        self.log = log
        self.q: queue.Queue = queue.Queue(maxsize=max(1, int(maxsize)))
        self.error: BaseException | None = None
        self.written: list[int] = []
        self._full_said = False
        self._thread = threading.Thread(target=self._work, name="acquire-writer", daemon=True)
        self._thread.start()

    def _work(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.error is not None:
                continue  # drain: nothing more is stored after a failure
            index, frame, row = item
            try:
                self.writer.write(index, frame)
                self.log.append(*row)
                self.written.append(index)
            except BaseException as exc:  # noqa: BLE001 - reported to the capture loop
                self.error = exc

    def put(self, index: int, frame: np.ndarray, row: tuple, *, block: bool = True) -> bool:
        """Queue frame ``index`` and its ``frames.csv`` row; False (with ``block=False``) when the queue is full."""
        if self.error is not None:
            raise self.error
        if not block:
            try:
                self.q.put_nowait((index, frame, row))
                return True
            except queue.Full:
                return False
        while True:
            try:
                self.q.put((index, frame, row), timeout=0.5)
                return True
            except queue.Full:
                if self.error is not None:
                    raise self.error from None
                if not self._full_said:
                    self._full_said = True
                    logger.warning("the disk cannot keep up: the writer's queue (%d frames) is full and the capture waits; "
                                   "the camera drops frames meanwhile (frames.csv's dropped column counts them)", self.q.maxsize)

    def close(self) -> BaseException | None:
        self.q.put(None)
        self._thread.join()
        return self.error


def describe_write_error(exc: BaseException) -> str:
    """Why a recording stopped, from the writer's error (one line)."""
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"disk full ({exc.strerror})"
    if isinstance(exc, OSError):
        return f"write error ({exc.strerror or exc})"
    return f"write error ({exc})"
