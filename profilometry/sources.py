"""Frames from video files, image folders and quoted globs.

:func:`open_source` turns the command line's SOURCE into a :class:`FrameSource`
whose iteration yields :class:`Frame` objects ``(index, image, name)``; a frame
that cannot be decoded comes as ``image=None`` (and is listed in
:attr:`FrameSource.failed`) so that the caller can store a NaN row and go on.
Times: ``t = index / fps - t0`` (SPEC section 1), with the video's own frame
rate unless ``fps`` is given.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError

__all__ = ["Frame", "FrameSource", "VideoSource", "ImageSequence", "open_source", "IMAGE_SUFFIXES", "frame_times"]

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
        return cv2.imdecode(self.encoded, cv2.IMREAD_COLOR)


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
    """

    name: str
    count: int | None = None
    fps: float | None = None
    failed: list = field(default_factory=list)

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
        return ImageSequence(s, paths)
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
        raise InputError(f"--fps: must be positive, got {fps}")
    return np.asarray(indices, dtype=np.float64) / float(fps) - float(t0)
