"""Frames from video files, image folders and quoted globs.

:func:`open_source` turns the command line's SOURCE into a :class:`FrameSource`
whose iteration yields :class:`Frame` objects ``(index, image, name)``; a frame
that cannot be decoded comes as ``image=None`` (and is listed in
:attr:`FrameSource.failed`) so that the caller can store a NaN row and go on.
Times: ``t = index / fps - t0`` (SPEC section 1), with the video's own frame
rate unless ``fps`` is given.  A folder of frames recorded by ``profilometry
acquire`` has a frames log, ``frames.csv`` (columns ``frame,t_capture_s,
dropped,...``, one row per stored frame), in the folder or beside it; its
``t_capture_s`` then gives the frame times (:attr:`FrameSource.times`), so that
dropped frames leave gaps in time instead of shifting every later frame.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from profilometry.core.errors import InputError
from profilometry.core.log import get_logger
from profilometry.io.frames import FRAME_LOG, read_frames_csv

__all__ = ["decode_jpeg_rows", "Frame", "FrameSource", "VideoSource", "ImageSequence", "open_source", "IMAGE_SUFFIXES", "frame_times",
           "FRAME_LOG", "decode_jpeg", "source_sha256"]

logger = get_logger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")


@dataclass
class Frame:
    """One frame: its index in the source, the image (None if undecodable) and a name.

    A source read with ``encoded=True`` gives the compressed JPEG bytes in
    ``encoded`` (and ``image=None``) so that decoding can run in worker
    threads; :meth:`decoded` returns the image either way (None if undecodable).
    """

    index: int
    image: np.ndarray | None
    name: str
    encoded: np.ndarray | None = None

    def decoded(self) -> np.ndarray | None:
        if self.image is not None or self.encoded is None:
            return self.image
        return decode_jpeg(self.encoded)


try:  # libjpeg-turbo with its fast options: 1.5x FFmpeg's and 2x cv2.imdecode's speed on MJPG frames
    import simplejpeg as _simplejpeg
except ImportError:  # pragma: no cover - optional
    _simplejpeg = None


def decode_jpeg(data: np.ndarray) -> np.ndarray | None:
    """Decode one JPEG (an MJPG video's frame) into BGR uint8 (H, W, 3); None if it cannot be decoded.

    With the optional package ``simplejpeg`` installed, libjpeg-turbo decodes
    with its fast integer IDCT and plain chroma upsampling (grey levels differ
    from OpenCV's by 0.35 on average; on ``benchmarks/extract.py``'s frames
    the height error changes by less than 0.005 mm) in about 6 ms per
    1600x1200 frame instead of 9 to 14 ms; otherwise ``cv2.imdecode``.
    """
    if _simplejpeg is not None:
        try:
            return _simplejpeg.decode_jpeg(np.ascontiguousarray(data).reshape(-1), colorspace="BGR", fastdct=True, fastupsample=True)
        except (ValueError, TypeError, RuntimeError):
            pass  # not a baseline JPEG simplejpeg reads: let OpenCV try
    img = cv2.imdecode(np.ascontiguousarray(data).reshape(-1), cv2.IMREAD_COLOR)
    return img if img is not None and img.size else None


def _jpeg_frame_header(head: bytes) -> tuple[int, int, int, int] | None:
    """``(offset of the height field, height, width, MCU height)`` of a sequential Huffman JPEG; None otherwise.

    Walks the marker segments of ``head`` (the first bytes of the file) to the
    start-of-frame segment (SOF0 baseline or SOF1 extended); progressive,
    lossless and arithmetic-coded JPEGs give None.
    """
    n = len(head)
    if n < 4 or head[0] != 0xFF or head[1] != 0xD8:
        return None
    i = 2
    while i + 4 <= n:
        if head[i] != 0xFF:
            return None
        m = head[i + 1]
        if m == 0xFF:  # fill byte
            i += 1
            continue
        if m == 0x01 or 0xD0 <= m <= 0xD8:  # markers without a length
            i += 2
            continue
        if m in (0xC0, 0xC1):
            p = i + 4
            if p + 6 > n:
                return None
            nc = head[p + 5]
            if nc < 1 or p + 6 + 3 * nc > n:
                return None
            vmax = max(head[p + 6 + 3 * k + 1] & 0x0F for k in range(nc))
            return p + 1, (head[p + 1] << 8) | head[p + 2], (head[p + 3] << 8) | head[p + 4], 8 * max(vmax, 1)
        if m == 0xDA or (0xC2 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC)):
            return None
        i += 2 + ((head[i + 2] << 8) | head[i + 3])
    return None


def decode_jpeg_rows(data: np.ndarray, rows: int, *, out: np.ndarray | None = None) -> np.ndarray | None:
    """Decode only the top ``rows`` rows of a JPEG (an MJPG video's frame); None where it cannot.

    A sequential JPEG is coded top to bottom in rows of MCUs (8 or 16 px
    high), each decoded without the rows below: declaring a smaller height
    in the frame header (a copy of the bytes with two bytes changed) makes
    libjpeg-turbo (``simplejpeg``) decode the MCU rows that cover ``rows`` and
    ignore the rest, at a cost about proportional to the rows decoded.  The
    rows are the very pixels of a whole decode (plain chroma upsampling, as
    :func:`decode_jpeg`; tested for 4:4:4, 4:2:2, 4:2:0 and 4:1:1).

    Parameters
    ----------
    data : ndarray of uint8
        The JPEG bytes.
    rows : int
        Number of rows needed from the top (px).
    out : ndarray of uint8, shape (H, W, 3), C-contiguous, optional
        A buffer to decode into (reused from frame to frame, it saves an
        allocation and the zeroing of the frame); its rows below the decoded
        ones are left as they were.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3), BGR, or None
        The full-size image (``out`` when given), decoded in the MCU rows
        covering ``rows`` and 0 below (or left as they were in ``out``);
        None without ``simplejpeg``, for other JPEG kinds, or when the data
        cannot be decoded so (the caller then decodes it whole).
    """
    if _simplejpeg is None:
        return None
    buf = np.ascontiguousarray(data).reshape(-1)
    info = _jpeg_frame_header(bytes(buf[:65536]))
    if info is None:
        return None
    pos, H, W, mcu = info
    h = min(H, -(-max(int(rows), 1) // mcu) * mcu)
    if h >= H or W < 1:
        return None
    patched = buf.copy()
    patched[pos], patched[pos + 1] = h >> 8, h & 0xFF
    if out is None:
        out = np.zeros((H, W, 3), np.uint8)
    elif out.shape != (H, W, 3) or out.dtype != np.uint8 or not out.flags.c_contiguous:
        return None
    try:  # not strict: the bytes of the rows below are left unread
        top = _simplejpeg.decode_jpeg(patched, colorspace="BGR", fastdct=True, fastupsample=True, strict=False,
                                      buffer=out)
    except (ValueError, TypeError, RuntimeError):
        return None
    if top.shape != (h, W, 3):
        return None
    return out


@dataclass
class FrameSource:
    """Base class of frame sources.

    Attributes
    ----------
    name : str
        The source as given (path or pattern), for messages and the ``source`` attribute.
    count : int or None
        Number of frames when known.
    fps : float or None
        The source's own frame rate (videos) or None.
    failed : list of int
        Indices of frames that could not be decoded so far.
    times : ndarray of shape (count,) or None
        Capture time (s) of every frame from a frames log, or None (times
        then follow from the frame rate).
    times_from : str or None
        The frames log that gave ``times``.
    """

    name: str
    count: int | None = None
    fps: float | None = None
    failed: list = field(default_factory=list)
    times: np.ndarray | None = None
    times_from: str | None = None

    def frames(self, start: int = 0) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    def __iter__(self):
        return self.frames()


def _natural_key(p: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(p))]


class ImageSequence(FrameSource):
    """Images of a folder (sorted naturally: frame2 before frame10) or of a glob."""

    def __init__(self, name: str, paths: list[Path]):
        super().__init__(name=name, count=len(paths), fps=None)
        self.paths = paths

    def frames(self, start: int = 0) -> Iterator[Frame]:
        for i in range(int(start), len(self.paths)):
            p = self.paths[i]
            img = None
            try:
                data = np.fromfile(p, dtype=np.uint8)
                if data.size:
                    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
            except OSError:
                img = None
            if img is None:
                self.failed.append(i)
            yield Frame(i, img, p.name)


class VideoSource(FrameSource):
    """A video file read with ``cv2.VideoCapture`` (anything OpenCV decodes)."""

    max_consecutive_failures = 25

    def __init__(self, path: Path, *, encoded: bool = False):
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise InputError(f"{path}: OpenCV cannot open this video")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        code = int(cap.get(cv2.CAP_PROP_FOURCC))
        cap.release()
        super().__init__(name=str(path), count=n if n > 0 else None, fps=fps if np.isfinite(fps) and fps > 0 else None)
        self.path = Path(path)
        self.fourcc = "".join(chr((code >> (8 * k)) & 0xFF) for k in range(4))
        #: hand out compressed JPEG frames (MJPG videos only) for decoding in worker threads
        self.encoded = bool(encoded)

    def _open(self):
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise InputError(f"{self.path}: OpenCV cannot open this video")
        raw = False
        if self.encoded and self.fourcc.upper() in ("MJPG", "MJPEG", "JPEG"):
            raw = bool(cap.set(cv2.CAP_PROP_FORMAT, -1))
        return cap, raw

    def frames(self, start: int = 0) -> Iterator[Frame]:
        cap, raw = self._open()
        try:
            i = 0
            if start > 0:
                cap.set(cv2.CAP_PROP_POS_FRAMES, int(start))
                pos = int(cap.get(cv2.CAP_PROP_POS_FRAMES))
                if pos != int(start):  # seeking unsupported: read and drop
                    cap.release()
                    cap, raw = self._open()
                    for _ in range(int(start)):
                        if not cap.grab():
                            break
                i = int(start)
            failures = 0
            while True:
                ok = cap.grab()
                if not ok:
                    if self.count is not None and i < self.count and failures < self.max_consecutive_failures:
                        failures += 1
                        self.failed.append(i)
                        yield Frame(i, None, f"frame {i}")
                        i += 1
                        continue
                    return
                ok, img = cap.retrieve()
                if not ok or img is None or img.size == 0:
                    failures += 1
                    self.failed.append(i)
                    yield Frame(i, None, f"frame {i}")
                elif raw:
                    failures = 0
                    yield Frame(i, None, f"frame {i}", encoded=img.reshape(-1))
                else:
                    failures = 0
                    yield Frame(i, img, f"frame {i}")
                i += 1
        finally:
            cap.release()


def _frame_number(path: Path, position: int) -> int:
    stem = path.stem
    digits = re.findall(r"\d+", stem)
    return int(digits[-1]) if digits else position


def _times_from_log(folder: Path, paths: list[Path]) -> tuple[np.ndarray | None, str | None]:
    """Frame times of an image folder from its frames log (in the folder or beside it), or (None, None)."""
    for log in (folder / FRAME_LOG, folder.parent / FRAME_LOG):
        if log.is_file():
            break
    else:
        return None, None
    entries = read_frames_csv(log)
    f, t = entries["frame"], entries["t_capture_s"]
    if len(f) < 2:
        return None, None
    numbers = np.array([_frame_number(p, i) for i, p in enumerate(paths)], dtype=np.int64)
    order = np.argsort(f)
    f, t = f[order], t[order]
    pos = np.searchsorted(f, numbers)
    listed = (pos < len(f)) & (f[np.minimum(pos, len(f) - 1)] == numbers)
    times = np.empty(len(paths))
    times[listed] = t[pos[listed]]
    if not listed.all():
        # an image without a row (e.g. written just before a crash): its time from the frame numbers, linearly
        period = float(np.median(np.diff(t) / np.maximum(np.diff(f), 1)))
        lo_f, hi_f = f[0], f[-1]
        n = numbers[~listed].astype(np.float64)
        times[~listed] = np.where(n < lo_f, t[0] + (n - lo_f) * period,
                                  np.where(n > hi_f, t[-1] + (n - hi_f) * period, np.interp(n, f, t)))
        logger.warning("%s: %d frames are not listed; their times are interpolated", log, int((~listed).sum()))
    return times, str(log)


def open_source(source: str | os.PathLike) -> FrameSource:
    """A video file, a folder of images or a glob pattern -> :class:`FrameSource`.

    Raises
    ------
    InputError
        If nothing matches, the folder has no images or the video cannot be opened.
    """
    s = str(source)
    p = Path(s)
    if p.is_dir():
        paths = sorted((q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES and q.is_file()), key=lambda q: _natural_key(q.name))
        if not paths:
            raise InputError(f"{s}: folder has no images ({', '.join(IMAGE_SUFFIXES)})")
        seq = ImageSequence(s, paths)
        seq.times, seq.times_from = _times_from_log(p, paths)
        if seq.times is not None and len(seq.times) > 1:
            dt = np.diff(seq.times)
            dt = dt[dt > 0]
            # the nominal rate (a lower quantile of the intervals: dropped frames only lengthen some)
            seq.fps = float(1.0 / np.percentile(dt, 25)) if len(dt) else None
        return seq
    if p.is_file():
        if p.suffix.lower() in IMAGE_SUFFIXES:
            return ImageSequence(s, [p])
        return VideoSource(p)
    if glob.has_magic(s):
        paths = sorted((Path(q) for q in glob.glob(s) if Path(q).is_file()), key=lambda q: _natural_key(str(q)))
        if not paths:
            raise InputError(f"{s}: no files match this pattern")
        return ImageSequence(s, paths)
    raise InputError(f"{s}: source not found (a video file, a folder of images or a quoted glob)")


def frame_times(indices, *, fps: float, t0: float = 0.0) -> np.ndarray:
    """Times (s) of frame indices: ``index / fps - t0``."""
    if not fps > 0:
        # names the flag, not the parameter: tests/profilometry/test_sources.py asserts "--fps" on this direct call
        raise InputError(f"--fps: must be positive, got {fps}")
    return np.asarray(indices, dtype=np.float64) / float(fps) - float(t0)


def source_sha256(src: FrameSource) -> str:
    """SHA-256 (hex) of a source: a video's bytes, or an image sequence's file names and bytes in order ("" for others).

    It is what outputs record as ``source_sha256`` (SPEC.md section 8) and what
    ``profilometry info`` checks the source against.
    """
    paths = [src.path] if isinstance(src, VideoSource) else list(src.paths) if isinstance(src, ImageSequence) else []
    if not paths:
        return ""
    h = hashlib.sha256()
    for p in paths:
        if isinstance(src, ImageSequence):
            h.update(Path(p).name.encode() + b"\0")
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()
