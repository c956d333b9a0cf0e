"""Training of the FC-DCNN-like feature network with PyTorch (optional extra ``train``).

Triplets come from scenes with ground truth: a 9x9 left patch (the network's receptive field), the
right patch at the true disparity (positive) and one offset by 2-6 px either way (negative). The
loss is the hinge ``max(0, margin + cos(f_L, f_neg) - cos(f_L, f_pos))`` with margin 0.2 (as the
thesis). The trained network is exported to ONNX for :mod:`heteronav.perception.cnn`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from heteronav.errors import InputError, MissingExtraError
from heteronav.progress import ProgressHook

#: Training scenes (Middlebury 2001), as for the classifiers; venus and tsukuba stay unseen.
CNN_TRAIN_SCENES = ("barn1", "bull", "poster", "sawtooth")


@dataclass(frozen=True)
class CNNTrainConfig:
    """Network and training settings (smaller than FC-DCNN's 64 filters x 5 layers, for 2 CPU cores)."""

    layers: int = 4
    filters: int = 16
    margin: float = 0.2
    samples_per_scene: int = 4000
    neg_offset_px: tuple[int, int] = (2, 6)
    batch: int = 256
    epochs: int = 2
    learning_rate: float = 1e-3
    threads: int = 2


@dataclass(frozen=True)
class CNNTrainLog:
    """What training did: per-epoch loss and triplet accuracy, and the time [s]."""

    config: CNNTrainConfig
    n_triplets: int
    epoch_loss: tuple[float, ...]
    epoch_accuracy: tuple[float, ...]
    time_s: float
    extra: dict = field(default_factory=dict)


def _torch():
    try:
        import torch
    except ImportError:
        raise MissingExtraError("torch", "train") from None
    return torch


def build_network(layers: int, filters: int):
    """The dense feature network: conv3x3 + tanh, each layer fed the input and all earlier outputs."""
    torch = _torch()
    nn = torch.nn

    class DenseFeatures(nn.Module):
        def __init__(self):
            super().__init__()
            self.convs = nn.ModuleList(nn.Conv2d(1 + i * filters, filters, 3, padding=1) for i in range(layers))

        def forward(self, x):
            feats = [x]
            y = x
            for conv in self.convs:
                y = torch.tanh(conv(torch.cat(feats, dim=1)))
                feats.append(y)
            return y

    return DenseFeatures()


def _triplets(scenes, cfg: CNNTrainConfig, gen: np.random.Generator, half: int):
    from heteronav.perception.cnn import normalise
    from heteronav.perception.learned import _grey

    L, P, N = [], [], []
    lo, hi = cfg.neg_offset_px
    for s in scenes:
        gl, gr = normalise(_grey(s.left)), normalise(_grey(s.right))
        gt = s.gt_px
        h, w = gt.shape
        ok = np.isfinite(gt)
        ok[:half] = ok[h - half:] = False
        ok[:, :half] = ok[:, w - half:] = False
        idx = np.flatnonzero(ok)
        pick = gen.choice(idx, size=min(cfg.samples_per_scene, idx.size), replace=False)
        r, c = np.divmod(pick, w)
        cp = np.floor(c - gt[r, c] + 0.5).astype(int)
        off = gen.integers(lo, hi + 1, pick.size) * gen.choice(np.array([-1, 1]), pick.size)
        cn = cp + off
        keep = (cp - half >= 0) & (cp + half < w) & (cn - half >= 0) & (cn + half < w)
        r, c, cp, cn = r[keep], c[keep], cp[keep], cn[keep]
        win = np.arange(-half, half + 1)
        rr = r[:, None, None] + win[None, :, None]
        L.append(gl[rr, c[:, None, None] + win[None, None, :]])
        P.append(gr[rr, cp[:, None, None] + win[None, None, :]])
        N.append(gr[rr, cn[:, None, None] + win[None, None, :]])
    return (np.concatenate(L)[:, None], np.concatenate(P)[:, None], np.concatenate(N)[:, None])


def train_cnn(scenes, cfg: CNNTrainConfig | None = None, rng=None, progress: ProgressHook | None = None):
    """Train the feature network on scenes with ground truth.

    Returns
    -------
    (torch.nn.Module, CNNTrainLog)

    Raises
    ------
    MissingExtraError
        Without PyTorch (extra ``train``).
    """
    torch = _torch()
    cfg = cfg or CNNTrainConfig()
    if cfg.layers < 1 or cfg.filters < 1:
        raise InputError(f"layers: expected >= 1 layers and filters, got {cfg.layers}, {cfg.filters}")
    gen = np.random.default_rng(rng)
    torch.manual_seed(int(gen.integers(2**31 - 1)))  # a torch Generator seeded from rng; nothing global is read
    torch.set_num_threads(cfg.threads)
    half = cfg.layers  # receptive field of `layers` 3x3 convolutions: (2 layers + 1) px
    Lp, Pp, Np = (torch.from_numpy(a) for a in _triplets(scenes, cfg, gen, half))
    net = build_network(cfg.layers, cfg.filters)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    n = Lp.shape[0]
    losses, accs = [], []
    t0 = time.perf_counter()
    steps = cfg.epochs * ((n + cfg.batch - 1) // cfg.batch)
    done = 0
    for _ in range(cfg.epochs):
        order = torch.from_numpy(gen.permutation(n))
        tot, right, count = 0.0, 0, 0
        for i in range(0, n, cfg.batch):
            b = order[i:i + cfg.batch]
            fl = net(Lp[b])[:, :, half, half]
            fp = net(Pp[b])[:, :, half, half]
            fn = net(Np[b])[:, :, half, half]
            sp = torch.nn.functional.cosine_similarity(fl, fp, dim=1)
            sn = torch.nn.functional.cosine_similarity(fl, fn, dim=1)
            loss = torch.clamp(cfg.margin + sn - sp, min=0).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * b.numel()
            right += int((sp > sn).sum())
            count += b.numel()
            done += 1
            if progress and done % 50 == 0:
                progress(done, steps, "training the stereo CNN")
        losses.append(tot / count)
        accs.append(right / count)
    net.eval()
    return net, CNNTrainLog(cfg, int(n), tuple(losses), tuple(accs), time.perf_counter() - t0)


def export_onnx(net, path) -> None:
    """Export the feature network to ONNX with dynamic height and width, atomically."""
    torch = _torch()
    from heteronav.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        torch.onnx.export(net, torch.zeros(1, 1, 32, 32), str(tmp), dynamo=False, input_names=["image"],
                          output_names=["features"], dynamic_axes={"image": {2: "h", 3: "w"},
                                                                   "features": {2: "h", 3: "w"}})
