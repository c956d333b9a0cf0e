"""PNG files encoded band by band: each band of rows filtered and deflated on its own.

A PNG's pixels are one zlib stream of filtered rows. Here every band of :data:`BAND_ROWS` rows is
filtered (PNG filter 1, *Sub*: each byte minus the byte of the pixel to its left, so a band needs
no row of another band) and deflated alone, ending with a sync flush (a byte-aligned, non-final
block) except the last band (the final block). The raw deflate streams are concatenated behind one
zlib header and closed with the Adler-32 of all the filtered bytes, combined from the bands' own
checksums (:func:`adler32_combine`, zlib's formula): the bands can be encoded anywhere, in any order
(the stitcher encodes the mosaic's bands on its workers), and the file is the same bytes whoever
encodes them. Any PNG reader decodes it; the pixels are the image's exactly.

Parameters follow :mod:`zlib` (RFC 1950/1951) and the PNG specification (RFC 2083).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from heteronav.errors import InputError

#: Rows per independently deflated band (the band boundaries are fixed: the file does not depend
#: on who encodes the bands).
BAND_ROWS = 128
#: zlib level and strategy of every band (run-length matching: fast, as OpenCV's PNG default).
LEVEL = 1
STRATEGY = zlib.Z_RLE
_BASE = 65521  # Adler-32's modulus
_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR = {1: 0, 3: 2, 4: 6}  # channels -> PNG colour type (grey, RGB, RGBA)


def adler32_combine(adler1: int, adler2: int, len2: int) -> int:
    """Adler-32 of ``A + B`` from ``adler32(A)``, ``adler32(B)`` and ``len(B)`` (zlib's
    ``adler32_combine``)."""
    rem = int(len2) % _BASE
    s1 = adler1 & 0xFFFF
    s2 = (rem * s1) % _BASE
    s1 = (s1 + (adler2 & 0xFFFF) + _BASE - 1) % _BASE
    s2 = (s2 + (adler1 >> 16) + (adler2 >> 16) + _BASE - rem) % _BASE
    return s1 | (s2 << 16)


def _filtered(band: np.ndarray) -> bytes:
    """(h, w[, c]) uint8 rows -> PNG scanlines with filter type 1 (Sub) [bytes]."""
    h, w = band.shape[:2]
    c = 1 if band.ndim == 2 else band.shape[2]
    flat = np.ascontiguousarray(band).reshape(h, w * c)
    out = np.empty((h, w * c + 1), np.uint8)
    out[:, 0] = 1
    out[:, 1:c + 1] = flat[:, :c]
    np.subtract(flat[:, c:], flat[:, :-c], out=out[:, c + 1:])  # modulo 256, as the filter is defined
    return out.tobytes()


def encode_band(band: np.ndarray, final: bool) -> tuple[bytes, int, int]:
    """One band of rows as a raw deflate stream.

    Parameters
    ----------
    band : (h, w) or (h, w, c) uint8 ndarray
        The rows, in the file's channel order (RGB for a colour PNG).
    final : bool
        Whether this is the image's last band (its stream ends the deflate data).

    Returns
    -------
    (bytes, int, int)
        The deflate stream, the Adler-32 of the band's filtered bytes and their length.
    """
    raw = _filtered(band)
    co = zlib.compressobj(LEVEL, zlib.DEFLATED, -15, 9, STRATEGY)
    data = co.compress(raw) + co.flush(zlib.Z_FINISH if final else zlib.Z_SYNC_FLUSH)
    return data, zlib.adler32(raw), len(raw)


def bands(shape) -> list[tuple[int, int]]:
    """The ``(first row, end row)`` of each band of an image of ``shape`` (rows first)."""
    rows = int(shape[0])
    return [(r, min(r + BAND_ROWS, rows)) for r in range(0, rows, BAND_ROWS)]


def assemble_png(encoded, width: int, height: int, channels: int = 3) -> bytes:
    """The PNG file of the bands :func:`encode_band` gave, in row order.

    Parameters
    ----------
    encoded : sequence of (bytes, int, int)
        Every band of :func:`bands`, in order (the last one encoded with ``final=True``).
    width, height : int
        The image's size [px].
    channels : {1, 3, 4}

    Raises
    ------
    InputError
        For an unsupported channel count or no bands.
    """
    if channels not in _COLOUR:
        raise InputError(f"channels: expected 1, 3 or 4, got {channels}")
    if not encoded:
        raise InputError("encoded: no bands")
    adler, parts = 1, []
    for data, a, n in encoded:
        adler = adler32_combine(adler, a, n)
        parts.append(data)
    stream = b"\x78\x01" + b"".join(parts) + struct.pack(">I", adler)

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", int(width), int(height), 8, _COLOUR[channels], 0, 0, 0)
    return _SIGNATURE + chunk(b"IHDR", ihdr) + chunk(b"IDAT", stream) + chunk(b"IEND", b"")


def encode_png(image: np.ndarray) -> bytes:
    """The PNG file of an (H, W) or (H, W, 1) grey, (H, W, 3) RGB or (H, W, 4) RGBA uint8 image,
    encoded here band by band
    (the same bytes as bands encoded elsewhere).

    Raises
    ------
    InputError
        Naming ``image``, for another dtype or shape.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3, 4)) \
            or img.shape[0] < 1 or img.shape[1] < 1:
        raise InputError(f"image: expected an (H, W) or (H, W, 1|3|4) uint8 array, got {img.dtype} {img.shape}")
    b = bands(img.shape)
    enc = [encode_band(img[r0:r1], k == len(b) - 1) for k, (r0, r1) in enumerate(b)]
    return assemble_png(enc, img.shape[1], img.shape[0], 1 if img.ndim == 2 else img.shape[2])


__all__ = ["BAND_ROWS", "adler32_combine", "assemble_png", "bands", "encode_band", "encode_png"]
