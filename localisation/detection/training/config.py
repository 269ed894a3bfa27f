"""The detector's training settings and the network's fixed shape (input size, strides, class
names), shared by the network, its data, its loss, its training and its export."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

log = logging.getLogger(__name__)


IMGSZ = 320
STRIDES = (8, 16, 32)
NAMES = {0: "orange"}


@dataclass
class TrainConfig:
    """Training settings; every random thing is seeded from ``seed``."""

    epochs: int = 30
    batch: int = 16
    lr: float = 2e-3
    weight_decay: float = 5e-4
    warmup_epochs: float = 1.0
    canvas: tuple[int, int] = (256, 320)  # (H, W) of training crops, as exported
    scale: tuple[float, float] = (0.65, 1.5)  # × the letterbox scale
    translate: float = 0.2  # fraction of the canvas
    flip: float = 0.5
    hsv: tuple[float, float, float] = (0.01, 0.5, 0.35)  # gains for hue, saturation, value
    plain_fraction: float = 0.2  # crops with no scale/translate (as inference sees them)
    box_gain: float = 5.0
    cls_gain: float = 1.0
    topk: int = 10
    conflict: str = "iou"  # which box a cell chosen by several goes to (see assign)
    ema_tau: float = 400.0  # updates
    bf16: bool = True  # autocast convolutions to bfloat16 (≈2× faster on CPUs with AMX/AVX-512)
    seed: int = 0
    width: tuple[int, ...] = (16, 24, 48, 96, 128)  # channels at strides 2…32
    neck: int = 48
    activation: str = "silu"  # as YOLOv8; or "relu" (see the module)
    val_every: int = 1
    threads: int = 1
    extra: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- network
