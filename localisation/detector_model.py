"""The shipped orange detector: a tiny anchor-free YOLO-style network, its training and export.

Needs the ``train`` extra (torch); importing this module does not (torch is imported inside the
functions), so ``localisation`` stays importable without it.

The network is exported (:mod:`localisation.detector_export`) with a fixed input ``images``
``float32 [1, 3, 256, 320]`` RGB/255, a 640×480 camera frame letterboxed as Ultralytics does
(grey 114), and gives ``output0`` ``[1, 5, N]``: box centre x, y, width and height in
input pixels, then the sigmoid score of the one class ``orange`` — the YOLOv8 layout (no
objectness, no NMS), so :class:`localisation.detection.OnnxDetector` runs it unchanged.

- Backbone: Conv-BN-SiLU, five stride-2 steps, a residual block after each of the last four.
  onnxruntime fuses a ReLU into its convolution, where SiLU is a separate pass over every
  feature map (a seventh of the inference time at 256×320). ``activation="relu"`` trains that
  network: 11 % faster, but held-out AP50 0.945 against SiLU's 0.950 (with ``neck=32`` as
  well, 27 % faster and 0.940), so the shipped detector keeps SiLU.
- Neck: a small FPN + PAN over strides 8, 16 and 32.
- Head per level: a shared 3×3 conv, then box distances (left, top, right, bottom) as
  ``softplus · stride`` from each cell centre, and one class logit.
- Assignment: task-aligned (as YOLOv8's TAL): for each box, the 10 cells inside it with the
  best ``score^0.5 · IoU^6`` are positives (a box too small to contain a cell centre gets the
  nearest stride-8 cell); class targets are the normalised alignment (IoU-aware), box loss is
  CIoU weighted by it, class loss BCE.
- Augmentation: random scale and translation (one affine warp from the full-size image,
  grey fill), horizontal flip, HSV jitter.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

IMGSZ = 320
STRIDES = (8, 16, 32)
PAD_VALUE = 114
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


@functools.cache
def _modules():
    """The torch modules, defined on first use (so that importing this file needs no torch)."""
    import torch
    import torch.nn.functional as F
    from torch import nn

    ACTIVATIONS = {"relu": nn.ReLU, "silu": nn.SiLU}

    class Conv(nn.Module):
        def __init__(self, c_in: int, c_out: int, k: int = 3, s: int = 1):
            super().__init__()
            self.conv = nn.Conv2d(c_in, c_out, k, s, k // 2, bias=False)
            self.bn = nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.03)
            self.act = nn.SiLU()

        def forward(self, x):
            return self.act(self.bn(self.conv(x)))

    class Residual(nn.Module):
        """A 1×1 then 3×3 bottleneck with a skip: cheap depth at a fixed width."""

        def __init__(self, c: int):
            super().__init__()
            self.a = Conv(c, c // 2, 1)
            self.b = Conv(c // 2, c, 3)

        def forward(self, x):
            return x + self.b(self.a(x))

    class TinyDetector(nn.Module):
        def __init__(
            self, width=(16, 24, 48, 96, 128), neck: int = 48, nc: int = 1, activation="silu"
        ):
            super().__init__()
            if activation not in ACTIVATIONS:
                raise ValueError(f"activation {activation!r}: one of {', '.join(ACTIVATIONS)}")
            c1, c2, c3, c4, c5 = width
            self.nc = nc
            self.stem = Conv(3, c1, 3, 2)
            self.s2 = nn.Sequential(Conv(c1, c2, 3, 2), Residual(c2))
            self.s3 = nn.Sequential(Conv(c2, c3, 3, 2), Residual(c3))
            self.s4 = nn.Sequential(Conv(c3, c4, 3, 2), Residual(c4))
            self.s5 = nn.Sequential(Conv(c4, c5, 3, 2), Residual(c5))
            n = neck
            self.lat5 = Conv(c5, n, 1)
            self.lat4 = Conv(c4, n, 1)
            self.lat3 = Conv(c3, n, 1)
            self.td4 = Conv(n, n, 3)
            self.td3 = Conv(n, n, 3)
            self.down3 = Conv(n, n, 3, 2)
            self.bu4 = Conv(n, n, 3)
            self.down4 = Conv(n, n, 3, 2)
            self.bu5 = Conv(n, n, 3)
            self.heads = nn.ModuleList(Conv(n, n, 3) for _ in STRIDES)
            self.box = nn.ModuleList(nn.Conv2d(n, 4, 1) for _ in STRIDES)
            self.cls = nn.ModuleList(nn.Conv2d(n, nc, 1) for _ in STRIDES)
            for conv, s in zip(self.cls, STRIDES, strict=True):
                # prior: about 5 objects per 640² image (as YOLOv8)
                nn.init.constant_(conv.bias, math.log(5 / nc / (640 / s) ** 2))
            for conv in self.box:
                nn.init.constant_(conv.bias, 1.0)
            for m in self.modules():
                if isinstance(m, Conv):
                    m.act = ACTIVATIONS[activation]()
            self.activation = activation
            self.export = False

        def features(self, x):
            p3 = self.s3(self.s2(self.stem(x)))
            p4 = self.s4(p3)
            p5 = self.s5(p4)
            l5 = self.lat5(p5)
            t4 = self.td4(self.lat4(p4) + F.interpolate(l5, scale_factor=2.0, mode="nearest"))
            t3 = self.td3(self.lat3(p3) + F.interpolate(t4, scale_factor=2.0, mode="nearest"))
            b4 = self.bu4(t4 + self.down3(t3))
            b5 = self.bu5(l5 + self.down4(b4))
            return [t3, b4, b5]

        def forward(self, x):
            """Training: ``(ltrb (B, N, 4) input pixels, logits (B, N, nc), anchors (N, 2),
            strides (N, 1))``. Export: ``(B, 4+nc, N)`` of cx, cy, w, h and sigmoid scores."""
            boxes, logits, anchors, strides = [], [], [], []
            mixed = self.training and torch.is_autocast_enabled("cpu")
            for i, (f, s) in enumerate(zip(self.features(x), STRIDES, strict=True)):
                h = self.heads[i](f)
                ny, nx = h.shape[2:]
                if mixed:  # bf16 features, fp32 outputs: box edges need the precision
                    with torch.autocast("cpu", enabled=False):
                        h = h.float()
                        boxes.append(self.box[i](h).flatten(2))
                        logits.append(self.cls[i](h).flatten(2))
                else:
                    boxes.append(self.box[i](h).flatten(2))
                    logits.append(self.cls[i](h).flatten(2))
                ys = (torch.arange(ny, dtype=x.dtype) + 0.5) * s
                xs = (torch.arange(nx, dtype=x.dtype) + 0.5) * s
                gy, gx = torch.meshgrid(ys, xs, indexing="ij")
                anchors.append(torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1))
                strides.append(torch.full((ny * nx, 1), float(s), dtype=x.dtype))
            anchors_t, strides_t = torch.cat(anchors), torch.cat(strides)
            ltrb = F.softplus(torch.cat(boxes, 2).float()) * strides_t.T[None]  # (B, 4, N)
            logit = torch.cat(logits, 2).float()  # (B, nc, N)
            if not self.export:
                return ltrb.transpose(1, 2), logit.transpose(1, 2), anchors_t, strides_t
            a = anchors_t.T[None]  # (1, 2, N)
            lt, rb = ltrb[:, :2], ltrb[:, 2:]
            cxcy = a + (rb - lt) / 2
            wh = lt + rb
            return torch.cat([cxcy, wh, logit.sigmoid()], 1)

    return {"Conv": Conv, "TinyDetector": TinyDetector}


def build_model(config: TrainConfig | None = None):
    """A fresh :class:`TinyDetector` (torch ``nn.Module``)."""
    config = config or TrainConfig()
    return _modules()["TinyDetector"](
        tuple(config.width), config.neck, len(NAMES), config.activation
    )


def count_parameters(model) -> int:
    return sum(p.numel() for p in model.parameters())


# --------------------------------------------------------------------------- boxes and loss


def box_iou_pairwise(a, b, eps: float = 1e-9):
    """IoU of boxes ``a (..., 4)`` and ``b (..., 4)`` xyxy, broadcast."""
    import torch

    lt = torch.maximum(a[..., :2], b[..., :2])
    rb = torch.minimum(a[..., 2:], b[..., 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area_a = (a[..., 2:] - a[..., :2]).clamp(min=0).prod(-1)
    area_b = (b[..., 2:] - b[..., :2]).clamp(min=0).prod(-1)
    return inter / (area_a + area_b - inter + eps)


def ciou(a, b, eps: float = 1e-7):
    """Complete IoU of paired xyxy boxes ``(..., 4)``."""
    import torch

    iou = box_iou_pairwise(a, b, eps)
    cw = torch.maximum(a[..., 2], b[..., 2]) - torch.minimum(a[..., 0], b[..., 0])
    ch = torch.maximum(a[..., 3], b[..., 3]) - torch.minimum(a[..., 1], b[..., 1])
    c2 = cw**2 + ch**2 + eps
    dx = a[..., 0] + a[..., 2] - b[..., 0] - b[..., 2]
    dy = a[..., 1] + a[..., 3] - b[..., 1] - b[..., 3]
    rho2 = (dx**2 + dy**2) / 4  # squared distance of the centres
    wa, ha = a[..., 2] - a[..., 0], (a[..., 3] - a[..., 1]).clamp(min=eps)
    wb, hb = b[..., 2] - b[..., 0], (b[..., 3] - b[..., 1]).clamp(min=eps)
    v = (4 / math.pi**2) * (torch.atan(wb / hb) - torch.atan(wa / ha)) ** 2
    with torch.no_grad():
        alpha = v / (v - iou + (1 + eps))
    return iou - (rho2 / c2 + v * alpha)


def assign(scores, pred_boxes, anchors, strides, gt_boxes, gt_mask, *, topk=10, conflict="iou"):
    """Task-aligned assignment (YOLOv8's TAL, one class).

    Args:
        scores: ``(B, N)`` predicted probabilities (detached).
        pred_boxes: ``(B, N, 4)`` predicted xyxy (detached).
        anchors: ``(N, 2)`` cell centres; strides ``(N, 1)``.
        gt_boxes: ``(B, M, 4)`` xyxy, padded; gt_mask ``(B, M)`` bool.
        conflict: a cell chosen by several boxes goes to the box its prediction overlaps most
            (``"iou"``, as YOLOv8) or to the ``"smallest"`` box (as FCOS).
    Returns:
        ``(target_boxes (B, N, 4), target_scores (B, N), fg (B, N) bool)``.
    """
    import torch

    B, N = scores.shape
    M = gt_boxes.shape[1]
    if M == 0:
        z = torch.zeros_like(scores)
        return torch.zeros_like(pred_boxes), z, z.bool()
    a = anchors[None, None]  # (1, 1, N, 2)
    g = gt_boxes[:, :, None]  # (B, M, 1, 4)
    inside = torch.cat([a - g[..., :2], g[..., 2:] - a], -1).amin(-1) > 1e-9  # (B, M, N)
    # A box too small to hold a cell centre gets its nearest stride-8 cell.
    fine = (strides[:, 0] == strides.min()).nonzero()[:, 0]
    centre = (gt_boxes[..., :2] + gt_boxes[..., 2:]) / 2  # (B, M, 2)
    dist = (centre[:, :, None] - anchors[None, None]).norm(dim=-1)  # (B, M, N)
    nearest = fine[dist[..., fine].argmin(-1)]  # (B, M)
    inside.scatter_(2, nearest[..., None], True)
    inside &= gt_mask[..., None]
    overlaps = box_iou_pairwise(g, pred_boxes[:, None]).clamp(min=0) * inside  # (B, M, N)
    metric = scores[:, None].pow(0.5) * overlaps.pow(6.0) * inside
    # ties (early in training every metric is ~0) go to the cells nearest the box centre
    rank = metric + 1e-12 * inside / (1.0 + dist)
    top = rank.topk(min(topk, N), dim=-1).indices  # (B, M, k)
    pos = torch.zeros_like(inside).scatter_(2, top, True) & inside
    # A cell claimed by several boxes keeps the one its prediction overlaps most (YOLOv8), or
    # the smallest box (FCOS); both trained to the same held-out AP here.
    multi = pos.sum(1, keepdim=True) > 1
    if multi.any():
        if conflict == "smallest":
            area = (gt_boxes[..., 2:] - gt_boxes[..., :2]).prod(-1)  # (B, M)
            best = torch.where(pos, area[..., None], torch.inf).argmin(1, keepdim=True)
            allowed = pos
        else:
            best = overlaps.argmax(1, keepdim=True)  # (B, 1, N)
            allowed = inside
        only_best = torch.zeros_like(pos).scatter_(1, best, True)
        pos = torch.where(multi, only_best & allowed, pos)
    fg = pos.any(1)  # (B, N)
    gt_idx = pos.float().argmax(1)  # (B, N)
    target_boxes = torch.gather(gt_boxes, 1, gt_idx[..., None].expand(B, N, 4))
    metric = metric * pos
    overlaps = overlaps * pos
    norm = metric * overlaps.amax(-1, keepdim=True) / (metric.amax(-1, keepdim=True) + 1e-9)
    target_scores = norm.amax(1) * fg
    return target_boxes, target_scores, fg


def detection_loss(out, gt_boxes, gt_mask, config: TrainConfig):
    """Total loss and its parts for a batch; ``out`` is the model's training output."""
    import torch
    import torch.nn.functional as F

    ltrb, logits, anchors, strides = out
    logits = logits[..., 0]
    pred = torch.cat([anchors[None] - ltrb[..., :2], anchors[None] + ltrb[..., 2:]], -1)
    with torch.no_grad():
        tb, ts, fg = assign(
            logits.sigmoid(),
            pred,
            anchors,
            strides,
            gt_boxes,
            gt_mask,
            topk=config.topk,
            conflict=config.conflict,
        )
    norm = ts.sum().clamp(min=1.0)
    cls = F.binary_cross_entropy_with_logits(logits, ts, reduction="sum") / norm
    box = ((1.0 - ciou(pred[fg], tb[fg])) * ts[fg]).sum() / norm if fg.any() else pred.sum() * 0
    total = config.box_gain * box + config.cls_gain * cls
    return total, {"box": box.item(), "cls": cls.item()}


# --------------------------------------------------------------------------- data


@dataclass
class Sample:
    image: np.ndarray  # uint8 (H, W, 3) RGB, full size
    boxes: np.ndarray  # (M, 4) xyxy pixels of the full image
    name: str
    scenario: str


def load_samples(data_dir: str | Path, *, names: list[str] | None = None) -> list[Sample]:
    """Images and their YOLO boxes (the JSON sidecars' ``in_yolo`` labels) from a dataset
    written by ``robot.sim.images.render_dataset``; ``names`` selects sidecars by stem."""
    import cv2

    root = Path(data_dir)
    files = sorted((root / "labels").glob("*.json"))
    if names is not None:
        wanted = set(names)
        files = [f for f in files if f.stem in wanted]
    out = []
    for f in files:
        meta = json.loads(f.read_text())
        bgr = cv2.imread(str(root / meta["image"]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"{root / meta['image']} is missing or unreadable")
        boxes = [lb["bbox_xyxy"] for lb in meta["labels"] if lb.get("in_yolo", True)]
        out.append(
            Sample(
                cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
                np.array(boxes, np.float32).reshape(-1, 4),
                f.stem,
                meta["scenario"],
            )
        )
    return out


def letterbox_params(h: int, w: int, size: int = IMGSZ) -> tuple[float, float, float]:
    """Scale and (left, top) padding of Ultralytics' centred letterbox to ``size``×``size``."""
    r = min(size / h, size / w)
    new_w, new_h = round(w * r), round(h * r)
    left = round((size - new_w) / 2 - 0.1)
    top = round((size - new_h) / 2 - 0.1)
    return r, float(left), float(top)


def letterbox(image: np.ndarray, size: int = IMGSZ) -> np.ndarray:
    """Ultralytics' letterbox (``auto=False``, centred, grey 114) of an RGB image."""
    import cv2

    h, w = image.shape[:2]
    r, left, top = letterbox_params(h, w, size)
    new_w, new_h = round(w * r), round(h * r)
    if (new_w, new_h) != (w, h):
        image = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    out = np.full((size, size, 3), PAD_VALUE, np.uint8)
    out[int(top) : int(top) + new_h, int(left) : int(left) + new_w] = image
    return out


def augment(
    sample: Sample, rng: np.random.Generator, config: TrainConfig
) -> tuple[np.ndarray, np.ndarray]:
    """One training crop ``uint8 (H, W, 3)`` of ``config.canvas`` and its boxes (xyxy)."""
    import cv2

    H, W = config.canvas
    h, w = sample.image.shape[:2]
    r0 = min(IMGSZ / h, IMGSZ / w)
    if rng.random() < config.plain_fraction:
        s, tx, ty = r0, (W - w * r0) / 2, (H - h * r0) / 2
    else:
        lo, hi = config.scale
        s = r0 * math.exp(rng.uniform(math.log(lo), math.log(hi)))
        tx = (W - w * s) / 2 + rng.uniform(-1, 1) * config.translate * W
        ty = (H - h * s) / 2 + rng.uniform(-1, 1) * config.translate * H
    flip = rng.random() < config.flip
    A = np.array([[s, 0.0, tx], [0.0, s, ty]])
    if flip:
        A = np.array([[-1.0, 0.0, W], [0.0, 1.0, 0.0]]) @ np.vstack([A, [0, 0, 1]])
    img = cv2.warpAffine(
        sample.image, A, (W, H), flags=cv2.INTER_LINEAR, borderValue=(PAD_VALUE,) * 3
    )
    img = hsv_jitter(img, rng, config.hsv)
    b = sample.boxes
    if len(b):
        x = b[:, [0, 2]] * A[0, 0] + A[0, 2]
        y = b[:, [1, 3]] * A[1, 1] + A[1, 2]
        boxes = np.stack([x.min(1), y.min(1), x.max(1), y.max(1)], 1)
        area0 = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, W)
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, H)
        bw, bh = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
        keep = (bw > 1.5) & (bh > 1.5) & (bw * bh > 0.2 * area0)
        boxes = boxes[keep]
    else:
        boxes = np.zeros((0, 4))
    return img, boxes.astype(np.float32)


def hsv_jitter(img: np.ndarray, rng: np.random.Generator, gains) -> np.ndarray:
    """Random hue, saturation and value gains through look-up tables (as Ultralytics)."""
    import cv2

    r = rng.uniform(-1, 1, 3) * np.asarray(gains) + 1
    hue, sat, val = cv2.split(cv2.cvtColor(img, cv2.COLOR_RGB2HSV))
    x = np.arange(256, dtype=np.float32)
    lut_h = ((x * r[0]) % 180).astype(np.uint8)
    lut_s = np.clip(x * r[1], 0, 255).astype(np.uint8)
    lut_v = np.clip(x * r[2], 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hue, lut_h), cv2.LUT(sat, lut_s), cv2.LUT(val, lut_v)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def _batch(samples, idx, rng, config):
    import torch

    imgs, boxes = [], []
    for i in idx:
        im, b = augment(samples[i], rng, config)
        imgs.append(im)
        boxes.append(b)
    x = torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2).float().div_(255)
    m = max(1, max(len(b) for b in boxes))
    gt = torch.zeros((len(idx), m, 4))
    mask = torch.zeros((len(idx), m), dtype=torch.bool)
    for j, b in enumerate(boxes):
        gt[j, : len(b)] = torch.from_numpy(b)
        mask[j, : len(b)] = True
    return x, gt, mask


# --------------------------------------------------------------------------- training


class _EMA:
    """Exponential moving average of the weights (BN buffers included), ramped up."""

    def __init__(self, model, tau: float):
        import copy

        self.ema = copy.deepcopy(model).eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.tau = tau
        self.updates = 0

    def update(self, model) -> None:
        import torch

        self.updates += 1
        d = 0.9995 * (1 - math.exp(-self.updates / self.tau))
        with torch.no_grad():
            msd = model.state_dict()
            for k, v in self.ema.state_dict().items():
                if v.dtype.is_floating_point:
                    v.mul_(d).add_(msd[k].detach(), alpha=1 - d)


def predict_letterboxed(model, images: list[np.ndarray], *, score_threshold=0.001, iou=0.6):
    """Run ``model`` (torch, export mode) on full images; per image a list of
    ``(xyxy, score)`` in original pixels after NMS — the same decode as OnnxDetector."""
    import torch

    out = []
    was = model.export
    model.export = True
    model.eval()
    try:
        with torch.no_grad():
            for image in images:
                x = torch.from_numpy(letterbox(image)).permute(2, 0, 1)[None].float() / 255
                pred = model(x)[0].numpy()
                out.append(decode_yolo(pred, image.shape[:2], score_threshold, iou))
    finally:
        model.export = was
    return out


def decode_yolo(pred: np.ndarray, image_hw, score_threshold: float, iou: float):
    """``[4+nc, N]`` YOLOv8 output of a 320×320 letterboxed image → ``[(xyxy, score)]`` in
    the original image after NMS, best first."""
    import cv2

    scores = pred[4:].max(0)
    keep = scores > score_threshold
    cxcywh, scores = pred[:4, keep].T, scores[keep]
    if not len(scores):
        return []
    xywh = cxcywh.copy()
    xywh[:, :2] -= cxcywh[:, 2:] / 2
    idx = cv2.dnn.NMSBoxes(xywh.astype(np.float64), scores.astype(np.float64), 0.0, iou)
    idx = np.asarray(idx, int).reshape(-1)
    idx = idx[np.argsort(-scores[idx], kind="stable")][:300]
    h, w = image_hw
    r, left, top = letterbox_params(h, w)
    res = []
    for i in idx:
        x0 = np.clip((xywh[i, 0] - left) / r, 0, w)
        y0 = np.clip((xywh[i, 1] - top) / r, 0, h)
        x1 = np.clip((xywh[i, 0] + xywh[i, 2] - left) / r, 0, w)
        y1 = np.clip((xywh[i, 1] + xywh[i, 3] - top) / r, 0, h)
        if x1 > x0 and y1 > y0:
            res.append(((float(x0), float(y0), float(x1), float(y1)), float(scores[i])))
    return res


def train(
    train_samples: list[Sample],
    val_samples: list[Sample],
    config: TrainConfig,
    *,
    metrics_path: str | Path | None = None,
    val_ignore: list[np.ndarray] | None = None,
):
    """Train a detector; returns ``(EMA model, history)``. Logs a line per epoch (loss parts,
    val AP50 of the EMA weights) and, if given, rewrites ``metrics_path`` after each epoch."""
    import torch

    from .detector_eval import average_precision

    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    model = build_model(config).to(memory_format=torch.channels_last)
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        (no_decay if p.ndim <= 1 or name.endswith(".bias") else decay).append(p)
    opt = torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": config.weight_decay},
            {"params": no_decay, "weight_decay": 0.0},
        ],
        lr=config.lr,
        betas=(0.9, 0.999),
    )
    ema = _EMA(model, config.ema_tau)
    steps_per_epoch = max(1, len(train_samples) // config.batch)
    total_steps = steps_per_epoch * config.epochs
    warmup = max(1, int(config.warmup_epochs * steps_per_epoch))
    history = {"config": asdict(config), "parameters": count_parameters(model), "epochs": []}
    val_gt = [s.boxes for s in val_samples]
    step = 0
    t_start = time.perf_counter()
    log.info(
        "training %d parameters on %d images (%d val), %d epochs × %d steps",
        history["parameters"],
        len(train_samples),
        len(val_samples),
        config.epochs,
        steps_per_epoch,
    )
    for epoch in range(config.epochs):
        model.train()
        order = rng.permutation(len(train_samples))
        sums = {"loss": 0.0, "box": 0.0, "cls": 0.0}
        t0 = time.perf_counter()
        for b in range(steps_per_epoch):
            idx = order[b * config.batch : (b + 1) * config.batch]
            x, gt, mask = _batch(train_samples, idx, rng, config)
            if step < warmup:
                lr = config.lr * (step + 1) / warmup
            else:
                progress = (step - warmup) / max(1, total_steps - warmup)
                lr = max(0.5 * config.lr * (1 + math.cos(math.pi * progress)), config.lr * 0.02)
            for group in opt.param_groups:
                group["lr"] = lr
            x = x.contiguous(memory_format=torch.channels_last)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=config.bf16):
                out = model(x)
            loss, parts = detection_loss(out, gt, mask, config)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            ema.update(model)
            step += 1
            sums["loss"] += loss.item()
            sums["box"] += parts["box"]
            sums["cls"] += parts["cls"]
        row = {k: v / steps_per_epoch for k, v in sums.items()}
        row.update(epoch=epoch + 1, lr=lr, seconds=round(time.perf_counter() - t0, 1))
        last = epoch + 1 == config.epochs
        if val_samples and ((epoch + 1) % config.val_every == 0 or last):
            dets = predict_letterboxed(ema.ema, [s.image for s in val_samples])
            row["val_ap50"] = average_precision(dets, val_gt, iou=0.5, ignore=val_ignore)
        history["epochs"].append(row)
        log.info(
            "epoch %d/%d: loss %.3f (box %.3f, cls %.3f), lr %.2g, val AP50 %s, %.0f s",
            epoch + 1,
            config.epochs,
            row["loss"],
            row["box"],
            row["cls"],
            lr,
            f"{row['val_ap50']:.4f}" if "val_ap50" in row else "–",
            row["seconds"],
        )
        if metrics_path:
            history["train_seconds"] = round(time.perf_counter() - t_start, 1)
            Path(metrics_path).write_text(json.dumps(history, indent=2) + "\n")
    history["train_seconds"] = round(time.perf_counter() - t_start, 1)
    return ema.ema, history
