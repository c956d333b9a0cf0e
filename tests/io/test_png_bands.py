"""PNG files encoded band by band (heteronav.io.png_bands): any reader decodes the exact pixels,
the bands can be encoded in any order anywhere, and the checksum combination is zlib's."""

import zlib

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.io import png_bands


def _decode(data: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB if img.shape[2] == 3 else cv2.COLOR_BGRA2RGBA)
    return img


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), h=st.integers(1, 40), w=st.integers(1, 40), c=st.sampled_from([0, 3, 4]),
       band_rows=st.integers(1, 17))
def test_decodes_to_the_exact_pixels_and_bands_encode_in_any_order(seed, h, w, c, band_rows):
    rng = np.random.default_rng(seed)
    shape = (h, w) if c == 0 else (h, w, c)
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    img[: h // 2] //= 16  # some runs for the compressor
    old = png_bands.BAND_ROWS
    png_bands.BAND_ROWS = band_rows
    try:
        data = png_bands.encode_png(img)
        b = png_bands.bands(img.shape)
        order = rng.permutation(len(b))  # encoded out of order, as workers would
        enc = {k: png_bands.encode_band(img[b[k][0]:b[k][1]], k == len(b) - 1) for k in order}
        again = png_bands.assemble_png([enc[k] for k in range(len(b))], w, h, 1 if c == 0 else c)
    finally:
        png_bands.BAND_ROWS = old
    assert np.array_equal(_decode(data), img)
    assert again == data
    assert data.startswith(b"\x89PNG\r\n\x1a\n")


@given(a=st.binary(max_size=3000), b=st.binary(max_size=70000))
def test_adler32_combine_is_zlibs(a, b):
    assert png_bands.adler32_combine(zlib.adler32(a), zlib.adler32(b), len(b)) == zlib.adler32(a + b)


def test_bad_input_names_the_argument():
    with pytest.raises(InputError, match="^image"):
        png_bands.encode_png(np.zeros((4, 4), np.float32))
    with pytest.raises(InputError, match="^image"):
        png_bands.encode_png(np.zeros((0, 4, 3), np.uint8))
    with pytest.raises(InputError, match="^channels"):
        png_bands.assemble_png([png_bands.encode_band(np.zeros((2, 2, 2), np.uint8), True)], 2, 2, 2)
