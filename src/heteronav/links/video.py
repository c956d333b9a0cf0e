"""H.264 video of camera frames, as the Tello streams it on UDP 11111 (PyAV, the ``robots`` extra).

:class:`H264Encoder` turns RGB frames into an Annex-B byte stream (SPS/PPS repeated before every
key frame, so a receiver can join or recover at the next one); :func:`packetize` cuts it into
UDP payloads of at most 1460 bytes, the drone's datagram size. :class:`H264Decoder` is the
receiver: it parses the byte stream as it arrives (datagrams are concatenated, so a NAL unit may
span several), decodes, and returns RGB frames. A stream that breaks is a named error, never a hang:
no SPS/PPS in the first ``max_bytes_without_sps`` bytes is a :class:`VideoError`; a cut or corrupt
packet is counted (:attr:`H264Decoder.corrupt`) and decoding resumes at the next key frame.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from heteronav.checks import image, positive
from heteronav.errors import InputError, MissingExtraError
from heteronav.links.errors import LinkError

#: Largest UDP payload of the Tello's video stream [bytes].
TELLO_VIDEO_DATAGRAM = 1460
#: H.264 NAL unit types: sequence and picture parameter sets, IDR slice.
NAL_SPS, NAL_PPS, NAL_IDR = 7, 8, 5


class VideoError(LinkError):
    """The video stream cannot be decoded (no SPS/PPS, corrupt beyond recovery)."""


def _av():
    try:
        import av
    except ImportError:
        raise MissingExtraError("av (PyAV)", "robots") from None
    return av


def nal_types(data: bytes) -> list[int]:
    """NAL unit types found after Annex-B start codes in ``data`` (for checks and tests)."""
    out = []
    i = data.find(b"\x00\x00\x01")
    while i >= 0 and i + 3 < len(data):
        out.append(data[i + 3] & 0x1F)
        i = data.find(b"\x00\x00\x01", i + 3)
    return out


class H264Encoder:
    """RGB frames -> H.264 Annex-B bytes (libx264, zero latency, a key frame every ``gop`` frames).

    Parameters
    ----------
    width_px, height_px : int
        Frame size (even numbers, as yuv420p needs).
    fps : float
        Nominal frame rate [Hz].
    gop : int
        Frames between key frames.
    crf : int
        x264's constant rate factor (0 lossless .. 51; 18-23 look clean): constant quality, so a
        moving marker stays as sharp as a still one.
    """

    def __init__(self, width_px: int, height_px: int, fps: float = 30.0, gop: int = 15, crf: int = 18):
        av = _av()
        if width_px % 2 or height_px % 2 or width_px <= 0 or height_px <= 0:
            raise InputError(f"width_px, height_px: expected positive even sizes, got {width_px} x {height_px}")
        positive("fps", fps)
        self.width, self.height = int(width_px), int(height_px)
        codec = av.CodecContext.create("libx264", "w")
        codec.width, codec.height = self.width, self.height
        codec.pix_fmt = "yuv420p"
        codec.time_base = Fraction(1, 1000)
        codec.framerate = Fraction(int(round(fps * 1000)), 1000)
        codec.gop_size = int(gop)
        codec.options = {"preset": "ultrafast", "tune": "zerolatency", "repeat-headers": "1", "crf": str(int(crf)),
                         "x264-params": f"keyint={int(gop)}:min-keyint={int(gop)}:scenecut=0:repeat-headers=1"}
        codec.open()
        self._codec = codec
        self._av = av
        self._pts = 0
        self._dt_ms = int(round(1000 / fps))

    def encode(self, rgb: np.ndarray) -> bytes:
        """Encode one (H, W, 3) uint8 RGB frame; returns the bytes produced (may be empty)."""
        img = image("rgb", rgb, 3)
        if img.shape[:2] != (self.height, self.width) or img.dtype != np.uint8:
            raise InputError(f"rgb: expected ({self.height}, {self.width}, 3) uint8, got {img.shape} {img.dtype}")
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24").reformat(
            format="yuv420p")
        frame.pts = self._pts
        self._pts += self._dt_ms
        return b"".join(bytes(p) for p in self._codec.encode(frame))


def packetize(data: bytes, size: int = TELLO_VIDEO_DATAGRAM) -> list[bytes]:
    """Cut a byte stream into datagrams of at most ``size`` bytes."""
    return [data[i:i + size] for i in range(0, len(data), size)]


class H264Decoder:
    """H.264 Annex-B bytes (in arbitrary chunks) -> RGB frames.

    Parameters
    ----------
    max_bytes_without_sps : int
        Raise :class:`VideoError` if this many bytes arrive without an SPS and PPS.
    """

    def __init__(self, max_bytes_without_sps: int = 2_000_000) -> None:
        av = _av()
        self._av = av
        self._codec = av.CodecContext.create("h264", "r")
        self.max_bytes_without_sps = int(max_bytes_without_sps)
        self.bytes_in = 0
        self.have_sps = self.have_pps = False
        self.frames = 0
        self.corrupt = 0
        self._tail = b""

    def feed(self, data: bytes) -> list[np.ndarray]:
        """Add bytes; return the (H, W, 3) uint8 RGB frames completed by them.

        Raises
        ------
        VideoError
            When ``max_bytes_without_sps`` bytes came without SPS and PPS (not an H.264 stream,
            or the parameter sets are missing).
        """
        self.bytes_in += len(data)
        if not (self.have_sps and self.have_pps):
            types = nal_types(self._tail + data)
            self.have_sps |= NAL_SPS in types
            self.have_pps |= NAL_PPS in types
            self._tail = (self._tail + data)[-3:]
            if not (self.have_sps and self.have_pps):
                if self.bytes_in > self.max_bytes_without_sps:
                    raise VideoError(f"video: no SPS/PPS in the first {self.bytes_in} bytes of the stream")
                return []
        out = []
        try:
            packets = self._codec.parse(data)
        except self._av.error.FFmpegError:
            self.corrupt += 1
            return []
        for pkt in packets:
            try:
                for frame in self._codec.decode(pkt):
                    out.append(frame.to_ndarray(format="rgb24"))
                    self.frames += 1
            except self._av.error.FFmpegError:
                self.corrupt += 1
        return out


__all__ = ["H264Decoder", "H264Encoder", "TELLO_VIDEO_DATAGRAM", "VideoError", "nal_types", "packetize"]
