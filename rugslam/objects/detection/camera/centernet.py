"""A small CenterNet-style network: objects as points on a stride-4 heatmap (Zhou et al., 2019).

The backbone is a plain stack of 3x3 convolutions (batch norm, ReLU) down to stride 32, read
back up to stride 4 by a feature pyramid (nearest upsampling plus 1x1 lateral projections), so
that a near pedestrian (150 px tall at the input) and a far one (10 px) both reach the head.
Three heads at stride 4 (Objects as Points, section 3), after one shared 3x3 layer:

- ``heat``: one heatmap per class, sigmoid; an object is a local peak at its box centre;
- ``size``: log of the box width and height in output cells (log, so that one L1 loss weighs
  a 3-cell and a 40-cell box alike);
- ``offset``: the centre's sub-cell position, what the stride-4 rounding lost.

Decoding keeps the cells that are the maximum of their 3x3 neighbourhood (the paper's max-pool
"NMS") and above a score. Everything here is written for this project from the paper.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Output stride of the heads (input px per heatmap cell).
STRIDE = 4
#: Channels of the backbone stages at strides 2, 4, 8, 16, 32 (narrow: ~0.13 GMAC at 320 x 240).
WIDTHS = (16, 24, 32, 48, 64)
#: Channels of the pyramid and the heads.
NECK = 32
#: Prior probability of an object at a cell, for the heatmap bias (the focal loss's start).
PRIOR = 0.01


def build_network(n_classes: int, widths: tuple[int, ...] = WIDTHS, neck: int = NECK) -> Any:
    """The torch module: (B, 3, H, W) float in 0..1 -> dict of heat (B, C, H/4, W/4) logits,
    size (B, 2, H/4, W/4) log cells, offset (B, 2, H/4, W/4) cells (H/4 rounded up, as each
    stride-2 convolution rounds)."""
    import torch
    from torch import nn
    from torch.nn import functional as F

    def conv(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
        layer = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        return nn.Sequential(layer, nn.BatchNorm2d(c_out), nn.ReLU())


    class CenterNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            chans = (3, *widths)
            # stride 2 has one conv, the deeper stages two (the second widens the receptive field)
            self.stages = nn.ModuleList(
                nn.Sequential(
                    conv(chans[k], chans[k + 1], 2), *([conv(chans[k + 1], chans[k + 1])] if k else [])
                )
                for k in range(len(widths))
            )
            self.lateral = nn.ModuleList(nn.Conv2d(w, neck, 1) for w in widths[1:])  # strides 4..32
            # one 3x3 layer shared by the three heads (at stride 4 it is most of the cost), then 1x1
            self.shared = nn.Sequential(nn.Conv2d(neck, neck, 3, 1, 1), nn.ReLU())
            self.heat = nn.Conv2d(neck, n_classes, 1)
            self.size = nn.Conv2d(neck, 2, 1)
            self.offset = nn.Conv2d(neck, 2, 1)
            with torch.no_grad():
                self.heat.bias.fill_(float(np.log(PRIOR / (1 - PRIOR))))

        def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
            feats = []
            for stage in self.stages:
                x = stage(x)
                feats.append(x)
            top = self.lateral[-1](feats[-1])
            for k in range(len(self.lateral) - 2, -1, -1):  # stride 16 down to 4
                lat = self.lateral[k](feats[k + 1])
                top = lat + F.interpolate(top, size=lat.shape[-2:], mode="nearest")
            p4 = self.shared(top)
            return {"heat": self.heat(p4), "size": self.size(p4), "offset": self.offset(p4)}

    return CenterNet()


def decode(
    heat: np.ndarray, size: np.ndarray, offset: np.ndarray, min_score: float, max_objects: int = 50
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (K, 4) in input px (u_min, v_min, u_max, v_max), scores (K,) and class indices (K,)
    of one image's head outputs: ``heat`` (C, h, w) probabilities, ``size`` and ``offset`` (2, h, w).

    A cell is an object when it is the maximum of its 3x3 neighbourhood in its class's heatmap
    and its probability reaches ``min_score``; the best ``max_objects`` are kept.
    """
    C, h, w = heat.shape
    padded = np.pad(heat, ((0, 0), (1, 1), (1, 1)), constant_values=-1.0)
    neighbourhood = np.max(
        np.stack([padded[:, dy : dy + h, dx : dx + w] for dy in range(3) for dx in range(3)]), axis=0
    )
    peak = (heat >= neighbourhood) & (heat >= min_score)
    c, y, x = np.nonzero(peak)
    scores = heat[c, y, x]
    order = np.argsort(-scores, kind="stable")[:max_objects]
    c, y, x, scores = c[order], y[order], x[order], scores[order]
    cx = (x + offset[0, y, x]) * STRIDE
    cy = (y + offset[1, y, x]) * STRIDE
    bw = np.exp(size[0, y, x]) * STRIDE
    bh = np.exp(size[1, y, x]) * STRIDE
    boxes = np.column_stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2]).astype(np.float64)
    return boxes, scores.astype(np.float64), c.astype(np.int64)
