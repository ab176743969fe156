"""What a frame file's header says before it is decoded: size, bit depth, orientation tag, an AVI's frame rate.

Cameras and phones write things a decoder obeys without a word (issue 32):

* an EXIF orientation tag on a JPEG (OpenCV's ``imread`` turns the picture),
  a display-rotation matrix on an MP4/MOV track (FFmpeg turns every frame): the
  pixels are no longer those the rig was calibrated on;
* 12-bit data in a 16-bit PNG (the top 4 bits zero): decoded to 8 bits, the
  laser line keeps 4 of its bits;
* a 30 000 x 30 000 PNG: decoding allocates GBs before anything is checked;
* an AVI whose stream header gives 0 frames per second: FFmpeg assumes 25.

The functions here read only headers (a few kB), so the opening of a source
(:func:`profilometry.io.sources.open_source`) can refuse such a file with one
line naming it, before any frame is decoded.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ImageHeader", "image_header", "MAX_IMAGE_PIXELS", "avi_stream_rate", "ORIENTATIONS"]

#: Most pixels of a frame decoded (2^28, a 16 384 x 16 384 image; a 100-megapixel camera is within it):
#: a larger header is a decompression bomb or a damaged file.
MAX_IMAGE_PIXELS = 1 << 28

#: EXIF orientation -> what a viewer (and OpenCV's decoder) does to the stored pixels.
ORIENTATIONS = {1: "as stored", 2: "mirrored left-right", 3: "rotated 180°", 4: "mirrored top-bottom",
                5: "transposed", 6: "rotated 90° clockwise", 7: "transversed", 8: "rotated 90° anticlockwise"}

#: Bytes read of a file's head: PNG's IHDR is in the first 33, a JPEG's EXIF and SOF in the first 64 kB.
HEAD_BYTES = 1 << 16


@dataclass(frozen=True)
class ImageHeader:
    """What an image file's header says.

    Attributes
    ----------
    kind : str
        ``"png"`` or ``"jpeg"``.
    width, height : int
        Pixels (0 where the header does not say).
    bit_depth : int
        Bits per sample (8 or 16 for PNG; 8 or 12 for JPEG).
    orientation : int
        The EXIF orientation tag (1: as stored; 1 too where there is none).
    """

    kind: str
    width: int
    height: int
    bit_depth: int
    orientation: int = 1


def _exif_orientation(app1: bytes) -> int:
    """The orientation tag (0x0112) of IFD0 of an EXIF APP1 segment's body (after ``Exif\\0\\0``); 1 if absent."""
    if len(app1) < 8 or app1[:2] not in (b"II", b"MM"):
        return 1
    e = "<" if app1[:2] == b"II" else ">"
    try:
        (ifd,) = struct.unpack_from(e + "I", app1, 4)
        (n,) = struct.unpack_from(e + "H", app1, ifd)
        for k in range(min(n, 512)):
            tag, typ, _count = struct.unpack_from(e + "HHI", app1, ifd + 2 + 12 * k)
            if tag == 0x0112 and typ == 3:
                (v,) = struct.unpack_from(e + "H", app1, ifd + 2 + 12 * k + 8)
                return int(v) if v in ORIENTATIONS else 1
    except struct.error:
        return 1
    return 1


def _jpeg(head: bytes) -> ImageHeader | None:
    i, n = 2, len(head)
    orientation, width, height, depth = 1, 0, 0, 8
    while i + 4 <= n:
        if head[i] != 0xFF:
            break
        m = head[i + 1]
        if m == 0xFF:
            i += 1
            continue
        if m == 0x01 or 0xD0 <= m <= 0xD8:
            i += 2
            continue
        size = (head[i + 2] << 8) | head[i + 3]
        body = head[i + 4:i + 2 + size]
        if m == 0xE1 and body[:6] == b"Exif\0\0":
            orientation = _exif_orientation(body[6:])
        elif 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC) and len(body) >= 5:
            depth, height, width = body[0], (body[1] << 8) | body[2], (body[3] << 8) | body[4]
            break
        elif m == 0xDA:
            break
        i += 2 + size
    return ImageHeader("jpeg", width, height, depth, orientation)


def image_header(path: str | os.PathLike) -> ImageHeader | None:
    """The header of a PNG or JPEG file (None for other formats or a file too short to say).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    ImageHeader or None
    """
    with open(path, "rb") as fh:
        head = fh.read(HEAD_BYTES)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 26 and head[12:16] == b"IHDR":
        width, height = struct.unpack(">II", head[16:24])
        return ImageHeader("png", int(width), int(height), int(head[24]))
    if head[:2] == b"\xff\xd8":
        return _jpeg(head)
    return None


def avi_stream_rate(path: str | os.PathLike) -> tuple[int, int] | None:
    """``(dwRate, dwScale)`` of an AVI file's first video stream header (frames per second = rate / scale); None if not an AVI.

    FFmpeg (hence OpenCV) reports 25 frames per second for a stream whose header
    gives a rate or scale of 0: the caller names the file instead.
    """
    p = Path(path)
    with open(p, "rb") as fh:
        head = fh.read(HEAD_BYTES)
    if head[:4] != b"RIFF" or head[8:12] != b"AVI ":
        return None
    i = head.find(b"strh")
    while i >= 0 and head[i + 8:i + 12] != b"vids":
        i = head.find(b"strh", i + 4)
    if i < 0 or i + 8 + 28 > len(head):
        return None
    # the chunk's data: fccType, fccHandler, dwFlags, wPriority, wLanguage, dwInitialFrames (20 bytes), dwScale, dwRate
    scale, rate = struct.unpack("<II", head[i + 8 + 20:i + 8 + 28])
    return int(rate), int(scale)
