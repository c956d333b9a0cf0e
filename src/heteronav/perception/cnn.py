"""FC-DCNN-like matching (thesis 3.1.2.2, after Hirner & Fraundorfer): inference without PyTorch.

A small densely connected network (each 3x3 convolution, with tanh, is fed the image and every
earlier layer's output) turns each grey image, normalised to zero mean and unit variance, into a
feature vector per pixel. The matching cost of disparity d is ``1 - cos(f_L(u, v), f_R(u - d, v))``;
winner takes all, then the usual post-processing (LR check, speckles, fill, 5x5 median).

The network ships as ONNX (``heteronav/data/stereo_fcdcnn.onnx``) and runs through OpenCV's DNN
module. Training (PyTorch, extra ``train``) is in :mod:`heteronav.perception.cnn_train`.
"""

from __future__ import annotations

from importlib import resources

import cv2
import numba as nb
import numpy as np

from heteronav.errors import InputError
from heteronav.perception.volume import wta_left_right

#: The shipped network (package data).
SHIPPED_ONNX = "stereo_fcdcnn.onnx"


def normalise(img: np.ndarray) -> np.ndarray:
    """(H, W) grey -> float32 with zero mean and unit standard deviation."""
    g = np.asarray(img, np.float32)
    return ((g - g.mean()) / max(float(g.std()), 1e-6)).astype(np.float32)


def load_network(path=None):
    """The ONNX feature network as an OpenCV DNN net (the shipped one by default)."""
    if path is None:
        data = resources.files("heteronav").joinpath("data", SHIPPED_ONNX).read_bytes()
        net = cv2.dnn.readNetFromONNX(np.frombuffer(data, np.uint8))
    else:
        try:
            net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            raise InputError(f"network: cannot read {str(path)!r} as ONNX ({exc})") from None
    return net


def features(net, grey: np.ndarray) -> np.ndarray:
    """(H, W, C) float32 unit-length features of a grey image."""
    net.setInput(normalise(grey)[None, None])
    f = net.forward()[0]  # (C, H, W)
    f = np.ascontiguousarray(np.transpose(f, (1, 2, 0)))
    f /= np.maximum(np.linalg.norm(f, axis=2, keepdims=True), 1e-6)
    return f


@nb.njit(cache=True, parallel=True)
def cosine_volume(fl, fr, dmin, ndisp):
    """(H, W, D) cost 1 - cos between left (u) and right (u - d) features; +inf off the image."""
    h, w, c = fl.shape
    cost = np.empty((h, w, ndisp), np.float32)
    for r in nb.prange(h):
        for u in range(w):
            for k in range(ndisp):
                x = u - dmin - k
                if x < 0 or x >= w:
                    cost[r, u, k] = np.inf
                    continue
                s = np.float32(0.0)
                for j in range(c):
                    s += fl[r, u, j] * fr[r, x, j]
                cost[r, u, k] = 1.0 - s
    return cost


def match_cnn(left: np.ndarray, right: np.ndarray, min_disp: int, max_disp: int, want_right: bool,
              network=None):
    """Backend of ``disparity(method="cnn")``; ``network`` is an ONNX path (default: the shipped one)."""
    net = load_network(network)
    fl = features(net, left)
    fr = features(net, right)
    vol = cosine_volume(fl, fr, int(min_disp), int(max_disp - min_disp + 1))
    return wta_left_right(vol, int(min_disp), 0.0, want_right)
