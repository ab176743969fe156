"""Frames from video files, image folders and quoted globs.

:func:`open_source` turns the command line's SOURCE into a :class:`FrameSource`
whose iteration yields :class:`Frame` objects ``(index, image, name)``; a frame
that cannot be decoded comes as ``image=None`` (and is listed in
:attr:`FrameSource.failed`) so that the caller can store a NaN row and go on.
Times: ``t = index / fps - t0`` (docs/spec.md §1), with the video's own frame
rate unless ``fps`` is given.  A video frame's index comes from the container,
never from counting the frames that decoded (issue 14): an MJPG AVI is read
through its index (:func:`avi_index`), any other video is numbered by its
frames' timestamps; so a frame lost to damaged bytes is a NaN row at its own
time and the frames after it keep theirs.  A folder of frames recorded by ``profilometry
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
from profilometry.io.imagecheck import MAX_IMAGE_PIXELS, ORIENTATIONS, avi_stream_rate, image_header
from profilometry.io.keyframes import key_frames

__all__ = ["decode_jpeg_rows", "Frame", "FrameSource", "VideoSource", "ImageSequence", "open_source", "IMAGE_SUFFIXES", "frame_times",
           "FRAME_LOG", "decode_jpeg", "AviIndex", "avi_index",
           "file_identity", "files_listing", "source_sha256", "check_images"]

logger = get_logger(__name__)

#: frames of an MJPG AVI tried for one the JPEG decoder reads
FIRST_DECODABLE_SEARCH = 50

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
    #: why there is no frame rate, where the source could have had one (an AVI header of 0 fps)
    fps_problem: str | None = None

    def frames(self, start: int = 0) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    def identity(self) -> dict:
        """What tells this source from another of the same name and length (for a resume's fingerprint).

        A video: its size, modification time and the SHA-256 of its first and
        last MB; images: the names, sizes and modification times of every file.
        """
        paths = getattr(self, "paths", None)
        if paths is not None:
            return {"images": len(paths), "listing": files_listing(paths)}
        return {"name": self.name, "count": self.count}

    def __iter__(self):
        return self.frames()


def _natural_key(p: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(p))]


#: bytes hashed at each end of a video for its identity (:meth:`FrameSource.identity`)
IDENTITY_BYTES = 1 << 20


def files_listing(paths) -> str:
    """SHA-256 of the names, sizes and modification times (ns) of ``paths``, in order.

    Parameters
    ----------
    paths : sequence of path-like
        The files (an image folder's frames).

    Returns
    -------
    str
        The hex digest: another file, one replaced or rewritten, one more or fewer change it.
    """
    h = hashlib.sha256()
    for q in paths:
        st = os.stat(q)
        h.update(f"{Path(q).name}\t{st.st_size}\t{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def file_identity(path: str | os.PathLike) -> dict:
    """What tells a file from another of the same name: its size, modification time and the SHA-256 of its first and last MB.

    Parameters
    ----------
    path : path-like
        The file (a video).

    Returns
    -------
    dict
        ``{"size": bytes, "mtime_ns": ns since the epoch, "sha256_ends": hex digest of the first and
        last :data:`IDENTITY_BYTES`}`` (the whole file when it is smaller than 2 MB).
    """
    p = Path(path)
    st = p.stat()
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        h.update(fh.read(IDENTITY_BYTES))
        if st.st_size > IDENTITY_BYTES:
            fh.seek(max(IDENTITY_BYTES, st.st_size - IDENTITY_BYTES))
            h.update(fh.read(IDENTITY_BYTES))
    return {"size": int(st.st_size), "mtime_ns": int(st.st_mtime_ns), "sha256_ends": h.hexdigest()}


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
            except (OSError, cv2.error):  # cv2.error: a header too large to allocate (a decompression bomb)
                img = None
            if img is None:
                self.failed.append(i)
            yield Frame(i, img, p.name)


# -- the frames of an AVI file from its index (issue 14, class 3) ---------------------------------------
#: a chunk of the ``movi`` list: two digits (the stream) and a kind (``dc`` compressed, ``db`` uncompressed video)
_VIDEO_KINDS = (b"dc", b"db")


@dataclass(frozen=True)
class AviIndex:
    """Where each frame of an AVI file's video stream lies in the file, in the container's frame order.

    Attributes
    ----------
    offsets : ndarray of int64, shape (n,)
        Byte offset of each frame's data (after its chunk header); -1 where the
        index entry is damaged (the frame is lost, its place in time kept).
    sizes : ndarray of int64, shape (n,)
        Bytes of each frame's data (0: lost or empty).
    source : str
        ``"OpenDML indx"``, ``"idx1"`` or ``"movi scan"`` (no index: chunks walked).
    estimated_after : int or None
        For a scan that had to skip damaged bytes: the first frame whose index is an estimate.
    """

    offsets: np.ndarray
    sizes: np.ndarray
    source: str
    estimated_after: int | None = None


def _u32(b: bytes, i: int) -> int:
    return int.from_bytes(b[i:i + 4], "little")


def _chunks(data: bytes, start: int, end: int) -> Iterator[tuple[int, bytes, int]]:
    """``(position, id, size)`` of the chunks between ``start`` and ``end`` (stops at the first that overruns)."""
    pos = start
    while pos + 8 <= end:
        cid, size = data[pos:pos + 4], _u32(data, pos + 4)
        if pos + 8 + size > end:
            return
        yield pos, cid, size
        pos += 8 + size + (size & 1)


def _avi_layout(path: Path) -> tuple[int, bytes, list[tuple[int, int]], int, int, int] | None:
    """``(video stream number, its indx chunk or b"", [(movi position, movi end)], idx1 position, idx1 size, streams)``; None if not an AVI."""
    with open(path, "rb") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
            return None
        size = path.stat().st_size
        stream, indx, movis, idx1, streams = None, b"", [], (-1, 0), 0
        riff_pos = 0
        while riff_pos + 12 <= size:  # the first RIFF "AVI " and, in an OpenDML file, further RIFF "AVIX"
            fh.seek(riff_pos)
            rh = fh.read(12)
            if len(rh) < 12 or rh[:4] != b"RIFF":
                break
            claimed = _u32(rh, 4)  # 0 in a recording cut before its headers were written
            riff_end = size if claimed < 4 else min(size, riff_pos + 8 + claimed)
            pos = riff_pos + 12
            while pos + 12 <= riff_end:
                fh.seek(pos)
                ch = fh.read(12)
                cid, csize = ch[:4], _u32(ch, 4)
                if cid == b"LIST" and ch[8:12] == b"hdrl" and stream is None:
                    fh.seek(pos + 12)
                    hdrl = fh.read(min(csize - 4, 1 << 20))
                    k = 0
                    for p, lid, lsize in _chunks(hdrl, 0, len(hdrl)):
                        if lid != b"LIST" or hdrl[p + 8:p + 12] != b"strl":
                            continue
                        subs = {sid: hdrl[q + 8:q + 8 + ssize] for q, sid, ssize in _chunks(hdrl, p + 12, p + 8 + lsize)}
                        if stream is None and subs.get(b"strh", b"")[:4] == b"vids":
                            stream, indx = k, subs.get(b"indx", b"")
                        k += 1
                    streams = k
                elif cid == b"LIST" and ch[8:12] == b"movi":
                    movis.append((pos + 8, riff_end if csize < 4 else min(riff_end, pos + 8 + csize)))
                elif cid == b"idx1" and idx1[0] < 0:
                    idx1 = (pos + 8, min(csize, riff_end - pos - 8))
                pos += 8 + csize + (csize & 1)
            riff_pos = riff_end + (riff_end & 1)
    if stream is None or not movis:
        return None
    return stream, indx, movis, idx1[0], idx1[1], streams


def _opendml_index(fh, indx: bytes, tag: bytes, size: int) -> AviIndex | None:
    """The frames from an OpenDML super index (``indx`` of ``ix##`` chunks); a damaged ``ix##`` loses its frames, not their times."""
    if len(indx) < 24 or indx[3] != 0:  # bIndexType 0: an index of indexes
        return None
    n = _u32(indx, 4)
    offsets, sizes = [], []
    for k in range(min(n, (len(indx) - 24) // 16)):
        e = 24 + 16 * k
        qw, duration = int.from_bytes(indx[e:e + 8], "little"), _u32(indx, e + 12)
        fh.seek(qw)
        head = fh.read(32) if 0 < qw < size else b""
        count = _u32(head, 12) if len(head) == 32 else 0
        ok = len(head) == 32 and head[:2] == b"ix" and head[11] == 1 and head[16:20] == tag and count <= max(duration, 1) * 4
        body = fh.read(8 * count) if ok else b""
        if not ok or len(body) < 8 * count:
            offsets += [-1] * duration
            sizes += [0] * duration
            continue
        base = int.from_bytes(head[20:28], "little")
        a = np.frombuffer(body, "<u4").reshape(-1, 2).astype(np.int64)
        offsets += list(base + a[:, 0])
        sizes += list(a[:, 1] & 0x7FFFFFFF)
    return AviIndex(np.asarray(offsets, np.int64), np.asarray(sizes, np.int64), "OpenDML indx") if offsets else None


def _idx1_index(fh, pos: int, n_bytes: int, movi: int, tag: bytes, single: bool) -> AviIndex | None:
    """The frames from an ``idx1`` chunk; an entry whose chunk id is damaged is a lost frame of a single-stream file."""
    fh.seek(pos)
    raw = fh.read(n_bytes - n_bytes % 16)
    if not raw:
        return None
    entries = [(raw[e:e + 4], _u32(raw, e + 8), _u32(raw, e + 12)) for e in range(0, len(raw), 16)]
    ours = [(cid[:2] == tag[:2] and cid[2:] in _VIDEO_KINDS) for cid, _, _ in entries]
    if not any(ours):
        return None
    # offsets count from the "movi" four-character code (the usual) or from the file's start: the one that finds
    # chunk headers where the first entries point (a damaged entry outvoted)
    votes = {movi - 4: 0, 0: 0}
    for off in [off for (_, off, _), mine in zip(entries, ours) if mine][:9]:
        for base in votes:
            fh.seek(base + off)
            votes[base] += fh.read(2) == tag[:2]
    base = max(votes, key=votes.get)
    offsets, sizes = [], []
    for (cid, off, sz), mine in zip(entries, ours):
        if mine:
            offsets.append(base + off + 8)
            sizes.append(sz)
        elif single and cid not in (b"rec ", b"JUNK"):  # the only stream's entry, damaged: a frame lost in its place
            offsets.append(-1)
            sizes.append(0)
    return AviIndex(np.asarray(offsets, np.int64), np.asarray(sizes, np.int64), "idx1")


def _find_header(fh, pos: int, end: int, tag: bytes) -> int:
    """Position of the next video chunk header (``##dc`` or ``##db``) after ``pos`` and before ``end``; -1 if none."""
    block = 1 << 20
    p = pos + 1
    while p < end:
        fh.seek(p)
        buf = fh.read(min(block + 3, end - p))
        hits = [k for k in (buf.find(tag[:2] + kind) for kind in _VIDEO_KINDS) if k >= 0]
        if hits:
            return p + min(hits)
        if len(buf) < 4:
            return -1
        p += len(buf) - 3
    return -1


def _scan_index(fh, movis: list[tuple[int, int]], tag: bytes) -> AviIndex | None:
    """The frames found by walking the ``movi`` lists (no index: a recording cut short); damaged bytes are skipped to the next frame.

    The file is read a chunk header at a time (a long recording is never
    loaded whole).  How many frames the skipped bytes held is estimated from
    the median frame size (and logged by the caller).
    """
    offsets, sizes, estimated_after = [], [], None
    for start, end in movis:
        pos = start + 4  # after "movi"
        while pos + 8 <= end:
            fh.seek(pos)
            head = fh.read(12)
            if len(head) < 8:
                break
            cid, size = head[:4], _u32(head, 4)
            if cid == b"LIST" and len(head) == 12:  # a "rec " list: its chunks follow
                pos += 12
                continue
            if pos + 8 + size <= end and (cid[:2].isdigit() or cid in (b"JUNK", b"ix" + tag[:2])):
                if cid[:2] == tag[:2] and cid[2:] in _VIDEO_KINDS:
                    offsets.append(pos + 8)
                    sizes.append(size)
                pos += 8 + size + (size & 1)
                continue
            # a damaged chunk header (or a frame cut short at the end): on to the next frame's header
            nxt = _find_header(fh, pos, end, tag)
            if nxt < 0:
                break
            typical = float(np.median(sizes)) + 8 if sizes else float(nxt - pos)
            lost = max(1, int(round((nxt - pos) / typical)))
            if estimated_after is None:
                estimated_after = len(offsets) + lost
            offsets += [-1] * lost
            sizes += [0] * lost
            pos = nxt
    if not offsets:
        return None
    return AviIndex(np.asarray(offsets, np.int64), np.asarray(sizes, np.int64), "movi scan", estimated_after)


def avi_index(path: str | os.PathLike) -> AviIndex | None:
    """The frames of an AVI file's video stream from the container: its OpenDML index, its ``idx1``, or a walk of its chunks.

    The frame number of every frame is its place in the index, so that a frame
    whose bytes (or chunk header) are damaged is lost in its place instead of
    shifting the later frames onto earlier times.

    Returns
    -------
    AviIndex or None
        None where the file is not an AVI with a video stream (or its headers are damaged).
    """
    p = Path(path)
    try:
        layout = _avi_layout(p)
        if layout is None:
            return None
        stream, indx, movis, idx1_pos, idx1_size, streams = layout
        tag = f"{stream:02d}dc".encode()
        size = p.stat().st_size
        with open(p, "rb") as fh:
            found = _opendml_index(fh, indx, tag, size) if indx else None
            if found is None and idx1_pos >= 0:
                found = _idx1_index(fh, idx1_pos, idx1_size, movis[0][0] + 4, tag, single=streams == 1)
            if found is None:
                found = _scan_index(fh, movis, tag)
    except (OSError, ValueError, IndexError, StopIteration):
        return None
    if found is None:
        return None
    inside = (found.offsets >= 0) & (found.offsets + found.sizes <= size)
    return AviIndex(np.where(inside, found.offsets, -1), np.where(inside, found.sizes, 0), found.source, found.estimated_after)


class VideoSource(FrameSource):
    """A video file: an MJPG AVI read through its index (:func:`avi_index`), anything else with ``cv2.VideoCapture``.

    A frame's number (hence its time) comes from the container, never from
    counting the frames that decoded: in an MJPG AVI it is the frame's place
    in the file's index, otherwise the frame's timestamp
    (``CAP_PROP_POS_MSEC`` times the frame rate).  A frame lost to damaged
    bytes (a chunk header too) is a frame with ``image=None`` at its own
    number, and the frames after it keep theirs.  In a video whose codec
    predicts frames from earlier ones, the frames after a lost one up to the
    next key frame (the container's table, :func:`~profilometry.io.keyframes.key_frames`)
    decode from a reference FFmpeg does not have: they are lost too.
    """

    max_consecutive_failures = 25

    def __init__(self, path: Path, *, encoded: bool = False):
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise InputError(f"{path}: OpenCV cannot open this video")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        code = int(cap.get(cv2.CAP_PROP_FOURCC))
        rotation = float(cap.get(cv2.CAP_PROP_ORIENTATION_META))
        cap.release()
        if np.isfinite(rotation) and round(rotation) % 360:
            # FFmpeg turns every frame by the track's display matrix: not the pixels the rig was calibrated on
            raise InputError(f"{path}: has a display-rotation tag of {round(rotation) % 360}° (a phone's recording?): its frames "
                             "would be turned from what the camera stored; remove the tag (re-mux with rotation 0) and "
                             "calibrate on frames read the same way")
        super().__init__(name=str(path), count=n if n > 0 else None, fps=fps if np.isfinite(fps) and fps > 0 else None)
        rate = avi_stream_rate(path)
        if rate is not None and (rate[0] == 0 or rate[1] == 0):
            # FFmpeg reports 25 fps for such a header: a frame rate nobody gave
            self.fps = None
            self.fps_problem = f"{path}: its AVI header gives {rate[0]}/{rate[1]} frames per second (none); give the frame rate"
        self.path = Path(path)
        self.fourcc = "".join(chr((code >> (8 * k)) & 0xFF) for k in range(4))
        #: hand out compressed JPEG frames (MJPG videos only) for decoding in worker threads
        self.encoded = bool(encoded)
        #: where each frame lies in an MJPG AVI file (None: frames read with OpenCV)
        self.index = self._jpeg_index()
        #: the key frames' numbers where the container lists them (None: every frame decodes on its own)
        self.keys = key_frames(self.path, self.fps) if self.index is None else None
        if self.index is not None:
            self.count = len(self.index.offsets)
            lost = int((self.index.offsets < 0).sum())
            if lost:
                logger.warning("%s: %d of %d frames have a damaged index entry (stored as NaN at their times)", path, lost, self.count)
            if self.index.estimated_after is not None:
                logger.warning("%s: no index and damaged bytes: the numbers (times) of frames from %d on are estimated from "
                               "the size of the bytes skipped", path, self.index.estimated_after)

    def identity(self) -> dict:
        return file_identity(self.path)

    def _jpeg_index(self) -> AviIndex | None:
        """The AVI index of an MJPG video whose frames the JPEG decoder reads; None otherwise."""
        if self.fourcc.upper() not in ("MJPG", "MJPEG", "JPEG"):
            return None
        idx = avi_index(self.path)
        if idx is None:
            return None
        with open(self.path, "rb") as fh:
            for off, size in zip(idx.offsets[:FIRST_DECODABLE_SEARCH], idx.sizes[:FIRST_DECODABLE_SEARCH]):
                if off >= 0 and size > 0:
                    fh.seek(int(off))
                    if decode_jpeg(np.frombuffer(fh.read(int(size)), np.uint8)) is not None:
                        return idx
        return None  # e.g. motion JPEG without Huffman tables: OpenCV (FFmpeg) decodes it

    def _open(self):
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise InputError(f"{self.path}: OpenCV cannot open this video")
        raw = False
        if self.encoded and self.fourcc.upper() in ("MJPG", "MJPEG", "JPEG"):
            raw = bool(cap.set(cv2.CAP_PROP_FORMAT, -1))
        return cap, raw

    def frames(self, start: int = 0) -> Iterator[Frame]:
        if self.index is not None:
            yield from self._indexed_frames(int(start))
        else:
            yield from self._captured_frames(int(start))

    def _lost(self, i: int) -> Frame:
        self.failed.append(i)
        return Frame(i, None, f"frame {i}")

    def _indexed_frames(self, start: int) -> Iterator[Frame]:
        with open(self.path, "rb") as fh:
            for i in range(start, len(self.index.offsets)):
                off, size = int(self.index.offsets[i]), int(self.index.sizes[i])
                data = None
                if off >= 0 and size > 0:
                    fh.seek(off)
                    data = np.frombuffer(fh.read(size), np.uint8)
                if data is None or len(data) < 4 or data[0] != 0xFF or data[1] != 0xD8:
                    yield self._lost(i)
                elif self.encoded:
                    yield Frame(i, None, f"frame {i}", encoded=data)
                else:
                    img = decode_jpeg(data)
                    yield self._lost(i) if img is None else Frame(i, img, f"frame {i}")

    def _number(self, cap) -> int | None:
        """The number of the frame just grabbed, from its timestamp; None where it has none."""
        ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
        if self.fps is None or not np.isfinite(ms) or ms < 0:
            return None
        return int(round(ms * self.fps / 1000.0))

    def _captured_frames(self, start: int) -> Iterator[Frame]:
        cap, raw = self._open()
        try:
            counter = 0  # the next frame's number by counting (where there are no timestamps)
            if start > 0:
                cap.set(cv2.CAP_PROP_POS_FRAMES, int(start))
                if int(cap.get(cv2.CAP_PROP_POS_FRAMES)) == start:
                    counter = start
                else:  # seeking unsupported or not exact: from the start, the frames before ``start`` dropped
                    cap.release()
                    cap, raw = self._open()
            i = start  # the next number handed out
            failures, last, timed = 0, None, self.fps is not None
            keys = None if self.keys is None else set(self.keys.tolist())
            broken = None  # the last lost frame while the frames after it decode from it (no key frame since)
            dependent: list[int] = []
            while failures < self.max_consecutive_failures:
                if not cap.grab():
                    failures += 1  # a lost frame: its number follows from the next frame's timestamp
                    continue
                j = self._number(cap) if timed else None
                if j is None or j == last:  # no timestamps: numbers by counting from here on
                    timed, j = False, counter + failures
                elif last is not None and j < last:  # a timestamp that goes back
                    j = last + 1
                failures, counter, last = 0, j + 1, j
                if j < i:
                    continue  # before ``start``
                while i < j:
                    yield self._lost(i)
                    broken = i if broken is None else broken
                    i += 1
                if broken is not None and keys is not None and i not in keys:
                    dependent.append(i)  # decoded from a lost reference: concealed, not the scene
                    yield self._lost(i)
                    i += 1
                    continue
                if dependent:
                    self._report_dependent(dependent, broken)
                    dependent = []
                broken = None
                ok, img = cap.retrieve()
                if not ok or img is None or img.size == 0:
                    yield self._lost(i)
                    broken = i if broken is None else broken
                elif raw:
                    yield Frame(i, None, f"frame {i}", encoded=img.reshape(-1))
                else:
                    yield Frame(i, img, f"frame {i}")
                i += 1
            if dependent:
                self._report_dependent(dependent, broken)
            while self.count is not None and i < self.count:  # lost at the end
                yield self._lost(i)
                i += 1
        finally:
            cap.release()

    def _report_dependent(self, frames: list[int], lost: int | None) -> None:
        which = ", ".join(map(str, frames)) if len(frames) <= 8 else f"{len(frames)} from {frames[0]} to {frames[-1]}"
        logger.warning("%s: frame%s %s come after lost frame %s before the next key frame: they decode from a missing "
                       "reference (stored as NaN)", self.path.name, "" if len(frames) == 1 else "s", which, lost)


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


def _is_frame(q: Path) -> bool:
    """An image file of a folder or glob: an image suffix, a regular file, not hidden (macOS's ``._frame_001.png``
    resource forks, a temporary ``.frame.png.part.png``)."""
    return q.suffix.lower() in IMAGE_SUFFIXES and not q.name.startswith(".") and q.is_file()


def check_images(paths: list[Path]) -> None:
    """Refuse, by the first image's header, frames a decoder would turn, shrink to nothing or not fit in memory.

    Raises
    ------
    InputError
        Naming the image: more than :data:`~profilometry.io.imagecheck.MAX_IMAGE_PIXELS`
        pixels (checked before decoding), an EXIF orientation other than 1 (OpenCV would
        turn the picture), or a 16-bit PNG holding data of 12 bits or fewer (decoded to
        8 bits, it keeps 4 of them).
    """
    first = paths[0]
    try:
        head = image_header(first)
    except OSError:
        return  # unreadable: a NaN row at its time, as any frame that does not decode
    if head is None:
        return
    if head.width * head.height > MAX_IMAGE_PIXELS:
        raise InputError(f"{first}: a {head.width} x {head.height} image ({head.width * head.height:.3g} pixels; at most "
                         f"{MAX_IMAGE_PIXELS:.3g} are decoded): a damaged header or a decompression bomb")
    if head.orientation != 1:
        raise InputError(f"{first}: its EXIF orientation tag is {head.orientation} ({ORIENTATIONS[head.orientation]}): the decoder "
                         "would turn the picture from what the camera stored; remove the tag (exiftool -Orientation=1 -n) "
                         "and calibrate on images read the same way")
    if head.kind == "png" and head.bit_depth == 16:
        img = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
        top = int(img.max()) if img is not None and img.size else 0
        if 0 < top < 4096:
            raise InputError(f"{first}: a 16-bit PNG whose largest value is {top} of 65535 ({top.bit_length()}-bit data): "
                             f"decoded to 8 bits it keeps the values 0 to {top >> 8}; scale it to the full 16-bit range "
                             "or save 8-bit frames")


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
        paths = sorted((q for q in p.iterdir() if _is_frame(q)), key=lambda q: _natural_key(q.name))
        if not paths:
            raise InputError(f"{s}: folder has no images ({', '.join(IMAGE_SUFFIXES)})")
        check_images(paths)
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
            check_images([p])
            return ImageSequence(s, [p])
        return VideoSource(p)
    if glob.has_magic(s):
        paths = sorted((Path(q) for q in glob.glob(s) if _is_frame(Path(q))), key=lambda q: _natural_key(str(q)))
        if not paths:
            raise InputError(f"{s}: no files match this pattern (no images: {', '.join(IMAGE_SUFFIXES)})")
        check_images(paths)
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

    It is what outputs record as ``source_sha256`` (docs/spec.md §8) and what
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
