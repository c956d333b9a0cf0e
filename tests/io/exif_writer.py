"""A minimal EXIF writer for the tests: little-endian TIFF with IFD0, an Exif IFD and a GPS IFD, in a JPEG.

Written from the TIFF 6.0 / Exif 2.3 layout (12-byte IFD entries; values over 4 bytes stored after the
IFDs at an offset), so the reader under test is checked against bytes it did not write itself.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

BYTE, ASCII, SHORT, LONG, RATIONAL = 1, 2, 3, 4, 5


def _value_bytes(typ: int, values) -> bytes:
    if typ == BYTE:
        return bytes(int(v) for v in values)
    if typ == ASCII:
        return values.encode("latin-1") + b"\x00"
    if typ == SHORT:
        return b"".join(struct.pack("<H", int(v)) for v in values)
    if typ == LONG:
        return b"".join(struct.pack("<I", int(v)) for v in values)
    if typ == RATIONAL:
        return b"".join(struct.pack("<II", int(round(v * 10000)), 10000) for v in values)
    raise ValueError(typ)


def _count(typ: int, values) -> int:
    return len(values) + 1 if typ == ASCII else len(values)


def tiff_bytes(ifd0: list, exif: list = (), gps: list = ()) -> bytes:
    """TIFF block: each list holds ``(tag, type, values)``; pointers to the Exif/GPS IFDs are added."""
    ifd0 = list(ifd0)
    sub = [(0x8769, list(exif)), (0x8825, list(gps))]
    sub = [(t, e) for t, e in sub if e]
    n_entries = [len(ifd0) + len(sub)] + [len(e) for _, e in sub]
    # layout: header (8) | IFD0 | sub IFDs | data area
    ifd_sizes = [2 + 12 * n + 4 for n in n_entries]
    ifd_offsets = np.cumsum([8] + ifd_sizes[:-1]).tolist()
    data_off = 8 + sum(ifd_sizes)
    data = bytearray()

    def entries(items):
        nonlocal data
        out = b""
        for tag, typ, values in sorted(items, key=lambda x: x[0]):
            raw = _value_bytes(typ, values)
            if len(raw) <= 4:
                out += struct.pack("<HHI", tag, typ, _count(typ, values)) + raw.ljust(4, b"\x00")
            else:
                out += struct.pack("<HHII", tag, typ, _count(typ, values), data_off + len(data))
                data += raw
        return out

    ptrs = [(t, LONG, [ifd_offsets[k + 1]]) for k, (t, _) in enumerate(sub)]
    blocks = [struct.pack("<H", n_entries[0]) + entries(ifd0 + ptrs) + struct.pack("<I", 0)]
    for _, e in sub:
        blocks.append(struct.pack("<H", len(e)) + entries(e) + struct.pack("<I", 0))
    return b"II*\x00" + struct.pack("<I", 8) + b"".join(blocks) + bytes(data)


def dji_xmp(yaw_deg: float, agl_m: float, pitch_deg: float = -90.0, roll_deg: float = 0.0) -> bytes:
    return (b"http://ns.adobe.com/xap/1.0/\x00<x:xmpmeta><rdf:Description "
            + f'drone-dji:GimbalYawDegree="{yaw_deg:+.2f}" drone-dji:GimbalPitchDegree="{pitch_deg:+.2f}" '
              f'drone-dji:GimbalRollDegree="{roll_deg:+.2f}" drone-dji:RelativeAltitude="{agl_m:+.3f}"'.encode()
            + b"/></x:xmpmeta>")


def gps_entries(lat: float, lon: float, alt: float) -> list:
    def dms(x):
        x = abs(x)
        d = int(x)
        m = int((x - d) * 60)
        return [d, m, (x - d - m / 60) * 3600]

    return [(1, ASCII, "N" if lat >= 0 else "S"), (2, RATIONAL, dms(lat)), (3, ASCII, "E" if lon >= 0 else "W"),
            (4, RATIONAL, dms(lon)), (5, BYTE, [0]), (6, RATIONAL, [alt])]


def write_jpeg(path, image: np.ndarray, tiff: bytes | None = None, xmp: bytes | None = None) -> None:
    """A JPEG of an RGB image with the given EXIF (TIFF block) and XMP packet as APP1 segments."""
    ok, enc = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    body = enc.tobytes()[2:]
    segs = b""
    for payload in ([b"Exif\x00\x00" + tiff] if tiff is not None else []) + ([xmp] if xmp is not None else []):
        segs += b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload
    with open(path, "wb") as f:
        f.write(b"\xff\xd8" + segs + body)
