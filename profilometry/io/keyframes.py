"""Which frames of a video are key frames, read from the container (ISO base media: MP4/MOV; Matroska: MKV/WebM).

A codec that predicts frames from earlier ones (MPEG-4, H.264, ...) decodes
the frames after a lost one, up to the next key frame, from a reference it
does not have: FFmpeg conceals the loss and hands out pictures that look like
frames but are not the scene (heights off by millimetres).  The container
says which frames are key frames (MP4's sync-sample table ``stss``, Matroska's
key-frame flag of each block), so that :class:`~profilometry.io.sources.VideoSource`
can store those dependent frames as lost too.

:func:`key_frames` returns the key frames' numbers in presentation order
(the numbers ``VideoSource`` gives frames: the timestamp times the frame
rate), or None where the container says nothing (every frame is then taken
as decodable on its own, which is what MP4 means by a missing ``stss`` and
what an intra-only codec such as MJPEG or FFV1 is).  Nothing here raises on
damaged bytes: a table that cannot be read is None.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

__all__ = ["key_frames"]

#: bytes of an MP4 ``moov`` box read at most; blocks of a Matroska file walked at most (else: None, every frame a key frame)
MAX_TABLE_BYTES = 64 << 20
MAX_BLOCKS = 1 << 22


def key_frames(path: str | os.PathLike, fps: float | None) -> np.ndarray | None:
    """Numbers (int64, sorted) of the key frames of the first video track of ``path``; None where all frames are.

    Parameters
    ----------
    path : path of the video file
    fps : float or None
        The frames per second that number the frames (``VideoSource.fps``);
        None: the frames are numbered by their order.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(12)
            if len(head) >= 8 and head[4:8] in (b"ftyp", b"moov", b"mdat", b"wide", b"free", b"skip"):
                return _mp4_key_frames(fh, p.stat().st_size, fps)
            if head[:4] == b"\x1a\x45\xdf\xa3":
                return _mkv_key_frames(fh, p.stat().st_size, fps)
    except (OSError, ValueError, struct.error, IndexError, ZeroDivisionError, OverflowError):
        return None
    return None


# -- ISO base media (MP4, MOV) --------------------------------------------------------------------

def _boxes(data: bytes, start: int, end: int):
    """(type, payload start, payload end) of the boxes in ``data[start:end]``."""
    pos = start
    while pos + 8 <= end:
        size, kind = struct.unpack_from(">I4s", data, pos)
        head = 8
        if size == 1:
            if pos + 16 > end:
                return
            size, head = struct.unpack_from(">Q", data, pos + 8)[0], 16
        elif size == 0:
            size = end - pos
        if size < head or pos + size > end:
            return
        yield kind, pos + head, pos + size
        pos += size


def _find_moov(fh, size: int) -> bytes | None:
    """The payload of the file's ``moov`` box (the top-level boxes walked from the file's start)."""
    pos = 0
    while pos + 8 <= size:
        fh.seek(pos)
        head = fh.read(16)
        n, kind = struct.unpack_from(">I4s", head, 0)
        skip = 8
        if n == 1:
            n, skip = struct.unpack_from(">Q", head, 8)[0], 16
        elif n == 0:
            n = size - pos
        if n < skip:
            return None
        if kind == b"moov":
            if n - skip > MAX_TABLE_BYTES:
                return None
            fh.seek(pos + skip)
            return fh.read(n - skip)
        pos += n
    return None


def _child(data: bytes, start: int, end: int, kind: bytes):
    for k, a, b in _boxes(data, start, end):
        if k == kind:
            return a, b
    return None


def _mp4_key_frames(fh, size: int, fps: float | None) -> np.ndarray | None:
    moov = _find_moov(fh, size)
    if moov is None:
        return None
    for kind, a, b in _boxes(moov, 0, len(moov)):
        if kind != b"trak":
            continue
        mdia = _child(moov, a, b, b"mdia")
        hdlr = mdia and _child(moov, *mdia, b"hdlr")
        if not hdlr or moov[hdlr[0] + 8:hdlr[0] + 12] != b"vide":
            continue
        mdhd = _child(moov, *mdia, b"mdhd")
        minf = _child(moov, *mdia, b"minf")
        stbl = minf and _child(moov, *minf, b"stbl")
        if not stbl or not mdhd:
            return None
        stss = _child(moov, *stbl, b"stss")
        if stss is None:
            return None  # no sync-sample table: every sample is a sync sample
        (n,) = struct.unpack_from(">I", moov, stss[0] + 4)
        sync = np.frombuffer(moov, ">u4", count=n, offset=stss[0] + 8).astype(np.int64) - 1  # 1-based samples
        return _presentation_numbers(moov, stbl, mdhd, sync, fps)
    return None


def _runs(moov: bytes, box, signed: bool) -> np.ndarray:
    """The per-sample values of a run-length table (``stts``: durations, ``ctts``: composition offsets)."""
    (n,) = struct.unpack_from(">I", moov, box[0] + 4)
    table = np.frombuffer(moov, ">u4", count=2 * n, offset=box[0] + 8).reshape(n, 2)
    counts = table[:, 0].astype(np.int64)
    values = (table[:, 1].astype(np.int32) if signed else table[:, 1]).astype(np.int64)  # signed: the same bits as int32
    if counts.sum() > MAX_BLOCKS:
        raise ValueError("table too long")
    return np.repeat(values, counts)


def _presentation_numbers(moov: bytes, stbl, mdhd, sync: np.ndarray, fps: float | None) -> np.ndarray:
    """Sync samples (decode order) as frame numbers (presentation order), through ``stts``, ``ctts`` and the time scale."""
    stts = _child(moov, *stbl, b"stts")
    if stts is None or fps is None:
        return np.unique(sync)
    version = moov[mdhd[0]]
    scale = struct.unpack_from(">I", moov, mdhd[0] + (20 if version == 1 else 12))[0]
    if scale <= 0:
        return np.unique(sync)
    durations = _runs(moov, stts, signed=False)
    dts = np.concatenate([[0], np.cumsum(durations)])[:len(durations)]
    ctts = _child(moov, *stbl, b"ctts")
    pts = dts.copy()
    if ctts is not None:
        offsets = _runs(moov, ctts, signed=moov[ctts[0]] == 1)
        m = min(len(offsets), len(pts))
        pts[:m] += offsets[:m]
    pts = pts - pts.min()
    sync = sync[(sync >= 0) & (sync < len(pts))]
    return np.unique(np.round(pts[sync] * fps / scale).astype(np.int64))


# -- Matroska (MKV, WebM) --------------------------------------------------------------------------

_SEGMENT, _CLUSTER, _TIMECODE, _SIMPLEBLOCK, _BLOCKGROUP, _BLOCK, _REFERENCE = (
    0x18538067, 0x1F43B675, 0xE7, 0xA3, 0xA0, 0xA1, 0xFB)
_INFO, _TIMECODE_SCALE, _TRACKS, _TRACK_ENTRY, _TRACK_NUMBER, _TRACK_TYPE = 0x1549A966, 0x2AD7B1, 0x1654AE6B, 0xAE, 0xD7, 0x83
_UNKNOWN = -1


def _vint(data: bytes, pos: int, *, marker: bool) -> tuple[int, int]:
    """An EBML variable-length integer at ``pos``: (value, length); with ``marker`` the length bit is kept (element IDs)."""
    first = data[pos]
    length = 1
    while length <= 8 and not first & (0x80 >> (length - 1)):
        length += 1
    if length > 8:
        raise ValueError("bad EBML integer")
    value = first if marker else first & (0xFF >> length)
    for k in range(1, length):
        value = (value << 8) | data[pos + k]
    if not marker and value == (1 << (7 * length)) - 1:
        value = _UNKNOWN
    return value, length


def _elements(fh, start: int, end: int):
    """(id, payload start, payload end) of the EBML elements of the file between ``start`` and ``end`` (read header by header).

    A segment of unknown size (a live recording's) runs to ``end``; any other element of unknown size is a ValueError.
    """
    pos = start
    while pos < end:
        fh.seek(pos)
        head = fh.read(12)
        if not head:
            return
        eid, n = _vint(head, 0, marker=True)
        size, m = _vint(head, n, marker=False)
        a = pos + n + m
        if size == _UNKNOWN and eid != _SEGMENT:
            raise ValueError("an element of unknown size inside the segment")  # its children and the rest mix: not walked
        b = end if size == _UNKNOWN else min(a + size, end)
        yield eid, a, b
        if size == _UNKNOWN:
            return
        pos = b


def _read(fh, a: int, b: int, most: int = 64) -> bytes:
    fh.seek(a)
    return fh.read(min(b - a, most))


def _uint(fh, a: int, b: int) -> int:
    return int.from_bytes(_read(fh, a, b, 8), "big")


def _block_head(fh, a: int, b: int) -> tuple[int, int, int]:
    """A (simple) block's track number, relative timecode and flags byte."""
    head = _read(fh, a, b, 12)
    track, n = _vint(head, 0, marker=False)
    return track, struct.unpack_from(">h", head, n)[0], head[n + 2]


def _mkv_key_frames(fh, size: int, fps: float | None) -> np.ndarray | None:
    seg = next(((a, b) for eid, a, b in _elements(fh, 0, size) if eid == _SEGMENT), None)
    if seg is None:
        return None
    scale, video, times, keys = 1_000_000, None, [], []
    for eid, a, b in _elements(fh, *seg):
        if eid == _INFO:
            for e, c, d in _elements(fh, a, b):
                if e == _TIMECODE_SCALE:
                    scale = _uint(fh, c, d)
        elif eid == _TRACKS:
            for e, c, d in _elements(fh, a, b):
                if e != _TRACK_ENTRY:
                    continue
                fields = {f: _uint(fh, g, h) for f, g, h in _elements(fh, c, d) if f in (_TRACK_NUMBER, _TRACK_TYPE)}
                if video is None and fields.get(_TRACK_TYPE) == 1:
                    video = fields.get(_TRACK_NUMBER)
        elif eid == _CLUSTER and video is not None:
            base = 0
            for e, c, d in _elements(fh, a, b):
                if e == _TIMECODE:
                    base = _uint(fh, c, d)
                elif e == _SIMPLEBLOCK:
                    track, rel, flags = _block_head(fh, c, d)
                    if track == video:
                        times.append(base + rel)
                        keys.append(bool(flags & 0x80))
                elif e == _BLOCKGROUP:
                    block, ref = None, False
                    for f, g, h in _elements(fh, c, d):
                        if f == _BLOCK:
                            block = (g, h)
                        elif f == _REFERENCE:
                            ref = True
                    if block is not None:
                        track, rel, _ = _block_head(fh, *block)
                        if track == video:
                            times.append(base + rel)
                            keys.append(not ref)
            if len(times) > MAX_BLOCKS:
                return None
    if not times or all(keys):
        return None
    t = np.asarray(times, np.int64)
    k = np.asarray(keys, bool)
    if fps is None:
        order = np.argsort(t, kind="stable")
        return np.flatnonzero(k[order]).astype(np.int64)
    seconds = (t - t.min()) * scale * 1e-9
    return np.unique(np.round(seconds[k] * fps).astype(np.int64))
