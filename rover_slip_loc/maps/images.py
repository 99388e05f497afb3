"""8-bit grayscale images for soil maps: binary PGM (P5) and PNG, read and written with the
standard library (``zlib``, ``struct``) and numpy -- no imaging dependency.

Arrays are ``(height, width)`` ``uint8`` in the file's row order: row 0 is the image's top row
(the map's north edge in map_server's convention; :mod:`rover_slip_loc.maps.soil_map` flips).
Every error is a :class:`~rover_slip_loc.errors.MapError` naming the file, what was wrong and
what is allowed.
"""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from rover_slip_loc.errors import MapError

MAX_SIDE = 32768
"""Largest width or height accepted [pixels] (a 32768^2 map is already 1 GiB)."""
ALLOWED_FORMATS = "binary PGM (P5, maxval <= 255) or 8-bit grayscale PNG (color type 0, bit depth 8, not interlaced)"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_COLOR_TYPES = {0: "grayscale", 2: "RGB", 3: "palette", 4: "grayscale+alpha", 6: "RGBA"}


def read_gray8(path: str | Path) -> np.ndarray:
    """The pixels of a binary PGM or 8-bit grayscale PNG file (chosen by its first bytes, not
    its name), ``(height, width)`` uint8, row 0 the top row. Raises MapError."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MapError(f"cannot read soil map image {path}: {exc.strerror}; allowed: {ALLOWED_FORMATS}") from None
    if data.startswith(b"P5"):
        return _decode_pgm(data, path)
    if data.startswith(PNG_SIGNATURE):
        return _decode_png(data, path)
    raise MapError(f"soil map image {path}: not a supported image (starts with {data[:8]!r}); allowed: {ALLOWED_FORMATS}")


def _check_size(width: int, height: int, path: Path) -> None:
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise MapError(f"soil map image {path}: size {width} x {height} pixels; allowed: 1..{MAX_SIDE} per side")


# -- PGM ------------------------------------------------------------------------------------


def _decode_pgm(data: bytes, path: Path) -> np.ndarray:
    # Header: "P5", width, height, maxval as ASCII decimals separated by whitespace, '#'
    # comments running to the end of their line; then exactly one whitespace byte and the pixels.
    fields: list[int] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(data) and (data[pos:pos + 1].isspace() or data[pos:pos + 1] == b"#"):
            if data[pos:pos + 1] == b"#":
                end = data.find(b"\n", pos)
                pos = len(data) if end < 0 else end
            pos += 1
        start = pos
        while pos < len(data) and data[pos:pos + 1].isdigit():
            pos += 1
        if pos == start:
            raise MapError(f"soil map image {path}: PGM header is truncated or malformed "
                           f"(expected width, height and maxval); allowed: {ALLOWED_FORMATS}")
        fields.append(int(data[start:pos]))
    if pos >= len(data) or not data[pos:pos + 1].isspace():
        raise MapError(f"soil map image {path}: PGM header does not end in a whitespace byte; allowed: {ALLOWED_FORMATS}")
    width, height, maxval = fields
    _check_size(width, height, path)
    if not 1 <= maxval <= 255:
        raise MapError(f"soil map image {path}: PGM maxval {maxval} ({'16' if maxval > 255 else '?'}-bit); "
                       f"allowed: 8-bit, maxval 1..255")
    pixels = data[pos + 1:]
    if len(pixels) != width * height:
        raise MapError(f"soil map image {path}: PGM of {width} x {height} pixels needs {width * height} bytes "
                       f"of pixels, the file has {len(pixels)}")
    image = np.frombuffer(pixels, dtype=np.uint8).reshape(height, width).copy()
    if int(image.max()) > maxval:
        raise MapError(f"soil map image {path}: a pixel value {int(image.max())} exceeds the PGM maxval {maxval}")
    return image


def write_pgm(path: str | Path, image: np.ndarray) -> None:
    """Write a ``(height, width)`` uint8 array as a binary PGM (maxval 255), row 0 on top."""
    image = _checked_array(image)
    height, width = image.shape
    Path(path).write_bytes(b"P5\n%d %d\n255\n" % (width, height) + image.tobytes())


# -- PNG ------------------------------------------------------------------------------------


def _png_chunks(data: bytes, path: Path):
    """(type, payload) of every chunk, CRCs checked."""
    pos = len(PNG_SIGNATURE)
    while pos < len(data):
        if pos + 8 > len(data):
            raise MapError(f"soil map image {path}: PNG is truncated (a chunk header at byte {pos})")
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        payload = data[pos + 8:pos + 8 + length]
        crc = data[pos + 8 + length:pos + 12 + length]
        if len(payload) != length or len(crc) != 4:
            raise MapError(f"soil map image {path}: PNG is truncated (chunk {kind!r} at byte {pos})")
        if struct.unpack(">I", crc)[0] != zlib.crc32(kind + payload):
            raise MapError(f"soil map image {path}: PNG chunk {kind!r} at byte {pos} fails its CRC (damaged file)")
        yield kind, payload
        pos += 12 + length
        if kind == b"IEND":
            return
    raise MapError(f"soil map image {path}: PNG has no IEND chunk (truncated)")


def _decode_png(data: bytes, path: Path) -> np.ndarray:
    header = None
    compressed = []
    for kind, payload in _png_chunks(data, path):
        if kind == b"IHDR":
            if len(payload) != 13:
                raise MapError(f"soil map image {path}: PNG IHDR has {len(payload)} bytes, not 13")
            header = struct.unpack(">IIBBBBB", payload)
        elif kind == b"IDAT":
            compressed.append(payload)
    if header is None:
        raise MapError(f"soil map image {path}: PNG has no IHDR chunk")
    width, height, depth, color, compression, filtering, interlace = header
    _check_size(width, height, path)
    if color != 0 or depth != 8:
        kind = _PNG_COLOR_TYPES.get(color, f"color type {color}")
        raise MapError(f"soil map image {path}: PNG is {depth}-bit {kind}; allowed: {ALLOWED_FORMATS}")
    if interlace != 0 or compression != 0 or filtering != 0:
        raise MapError(f"soil map image {path}: PNG interlace {interlace}, compression {compression}, "
                       f"filter method {filtering}; allowed: {ALLOWED_FORMATS}")
    try:
        raw = zlib.decompress(b"".join(compressed))
    except zlib.error as exc:
        raise MapError(f"soil map image {path}: PNG image data does not decompress ({exc})") from None
    stride = width + 1  # one filter-type byte, then one byte per pixel
    if len(raw) != stride * height:
        raise MapError(f"soil map image {path}: PNG of {width} x {height} pixels needs {stride * height} bytes "
                       f"of filtered rows, the data has {len(raw)}")
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, stride)
    image = np.empty((height, width), dtype=np.uint8)
    previous = np.zeros(width, dtype=np.uint8)
    for y in range(height):
        image[y] = previous = _unfilter(int(rows[y, 0]), rows[y, 1:], previous, path, y)
    return image


def _unfilter(kind: int, row: np.ndarray, up: np.ndarray, path: Path, y: int) -> np.ndarray:
    """Undo one scanline's PNG filter (1 byte per pixel: the left neighbour is the previous
    byte, 0 before the first). All sums are modulo 256."""
    if kind == 0:  # None
        return row.copy()
    if kind == 1:  # Sub: x = f + left, a running sum (uint8 arithmetic wraps modulo 256)
        return np.cumsum(row, dtype=np.uint8)
    if kind == 2:  # Up
        return row + up
    if kind in (3, 4):  # Average, Paeth: each byte needs the one decoded before it
        out = np.empty_like(row)
        left = upleft = 0
        f = row.tolist()
        b = up.tolist()
        for i in range(len(f)):
            above = b[i]
            if kind == 3:
                predictor = (left + above) >> 1
            else:  # the neighbour (left, above, upper-left) nearest to left + above - upper-left
                p = left + above - upleft
                pa, pb, pc = abs(p - left), abs(p - above), abs(p - upleft)
                predictor = left if pa <= pb and pa <= pc else (above if pb <= pc else upleft)
            left = (f[i] + predictor) & 0xFF
            out[i] = left
            upleft = above
        return out
    raise MapError(f"soil map image {path}: PNG row {y} has filter type {kind}; allowed: 0..4")


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write a ``(height, width)`` uint8 array as an 8-bit grayscale PNG (filter type 0)."""
    image = _checked_array(image)
    height, width = image.shape
    rows = np.hstack([np.zeros((height, 1), dtype=np.uint8), image])

    def chunk(kind: bytes, payload: bytes) -> bytes:
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))

    Path(path).write_bytes(
        PNG_SIGNATURE
        + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(rows.tobytes(), 9))
        + chunk(b"IEND", b""))


def _checked_array(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype != np.uint8 or 0 in image.shape:
        raise ValueError(f"image must be a non-empty 2-D uint8 array, got {image.dtype} of shape {image.shape}")
    return np.ascontiguousarray(image)
