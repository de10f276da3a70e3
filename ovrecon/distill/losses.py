"""The student's losses: per-class sigmoid focal segmentation on the cosine logits, plus the BAGD term.

Convention:
    Segmentation is a per-class sigmoid focal loss (Lin et al. 2017, gamma 2, alpha 0.25 as in
    CVT and GaussianLSS) over the supervised (class, cell) pairs, summed and divided by the number
    of supervised *positive* pairs (at least 1), as RetinaNet normalises it: a BEV grid is >98 %
    easy negatives, and averaging over every supervised pair made the loss (~1e-3) and its
    gradient too small for the network to learn anything at 0.5 threshold. ``"bce"`` (plain
    binary cross-entropy averaged over the supervised pairs) is the alternative. Beside it, a soft
    IoU (Jaccard) term per class present in the sample (`soft_iou_loss`) optimises the overlap
    that `evaluate` scores, and a second one (`group_iou_loss`) on the summed probability of a
    group of mutually exclusive classes (the vehicles), the quantity that `predict`'s exclusive
    decoding thresholds. The total is ``seg * focal + iou * soft IoU + group * group soft IoU +
    depth * depth CE + bagd * BAGD`` (`LossWeights`: 1.0, 1.0, 1.0, 1.0, 0.1; see docs/distill.md
    for how they were chosen).
"""

from __future__ import annotations

from dataclasses import dataclass

from ovrecon.errors import InvalidValueError, ShapeError

FOCAL_GAMMA = 2.0
FOCAL_ALPHA = 0.25


@dataclass(frozen=True)
class LossWeights:
    """Weights of the student's loss terms (see `ovrecon.distill.train` for how the defaults were chosen)."""

    seg: float = 1.0
    bagd: float = 0.1
    depth: float = 1.0
    iou: float = 1.0
    group: float = 1.0


def depth_loss(depth_logits, target):
    """Return the cross-entropy (a scalar) of depth logits [V, B, h, w] against bin targets [V, h, w] (-1 = no return).

    Averaged over the feature pixels with a LiDAR return; 0 (with a graph) where there is none.
    """
    import torch.nn.functional as F

    if tuple(target.shape) != (depth_logits.shape[0],) + tuple(depth_logits.shape[2:]):
        raise ShapeError(f"depth target: expected shape {(depth_logits.shape[0],) + tuple(depth_logits.shape[2:])}, "
                         f"got {tuple(target.shape)}")
    if not bool((target >= 0).any()):
        return depth_logits.sum() * 0.0
    return F.cross_entropy(depth_logits.float(), target, ignore_index=-1)


def focal_loss(logits, targets, supervised, gamma: float = FOCAL_GAMMA, alpha: float = FOCAL_ALPHA,
               normalise: str = "positives"):
    """Return the sigmoid focal loss (a scalar) summed over the supervised entries and normalised.

    Args:
        logits: [K, S, S]; targets: [K, S, S] in {0, 1}; supervised: [K, S, S] bool.
        normalise: "positives" (divide by max(1, supervised positives), RetinaNet) or
            "supervised" (divide by the supervised count: the mean).
    """
    import torch
    import torch.nn.functional as F

    for name, t in (("targets", targets), ("supervised", supervised)):
        if tuple(t.shape) != tuple(logits.shape):
            raise ShapeError(f"{name}: expected shape {tuple(logits.shape)}, got {tuple(t.shape)}")
    targets = targets.to(logits.dtype)
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p = torch.sigmoid(logits)
    p_t = p * targets + (1 - p) * (1 - targets)
    a_t = alpha * targets + (1 - alpha) * (1 - targets)
    loss = a_t * ce * (1 - p_t) ** gamma
    if normalise not in ("positives", "supervised"):
        raise InvalidValueError(f"normalise: expected 'positives' or 'supervised', got {normalise!r}")
    if int(supervised.sum()) == 0:
        return logits.sum() * 0.0
    count = supervised.sum() if normalise == "supervised" else (supervised & (targets > 0)).sum().clamp(min=1)
    return (loss * supervised.to(loss.dtype)).sum() / count


def soft_iou_loss(logits, targets, supervised):
    """Return 1 - the soft Jaccard index (a scalar), averaged over the classes with a supervised positive.

    Per class k: sum(p t) / sum(p + t - p t) over its supervised cells, p = sigmoid(logits) (the
    Lovasz-free soft IoU of Rahman and Wang 2016). Classes without a positive cell in the sample
    give no term (the focal loss keeps their cells empty); 0 (with a graph) where no class has one.
    Shapes as `focal_loss`.
    """
    import torch

    for name, t in (("targets", targets), ("supervised", supervised)):
        if tuple(t.shape) != tuple(logits.shape):
            raise ShapeError(f"{name}: expected shape {tuple(logits.shape)}, got {tuple(t.shape)}")
    mask = supervised.to(logits.dtype).flatten(1)
    t = targets.to(logits.dtype).flatten(1) * mask
    p = torch.sigmoid(logits.float()).flatten(1) * mask
    present = t.sum(dim=1) > 0
    if not bool(present.any()):
        return logits.sum() * 0.0
    inter = (p * t).sum(dim=1)
    union = (p + t - p * t).sum(dim=1)
    return (1.0 - inter[present] / union[present].clamp(min=1e-6)).mean()


def group_iou_loss(logits, targets, supervised, members):
    """Return 1 - the soft Jaccard index (a scalar) of a group of mutually exclusive classes taken as one class.

    The group's probability of a cell is min(1, sum_k p_k) over the `members` (channel indices)
    that have any supervised cell in the sample, the probability that the cell holds one of them
    when they exclude each other (one object per cell); its target is the union of theirs, over
    the cells supervised for all of them. 0 (with a graph) where no member is supervised or the
    group has no positive cell. Shapes as `focal_loss`.
    """
    import torch

    for name, t in (("targets", targets), ("supervised", supervised)):
        if tuple(t.shape) != tuple(logits.shape):
            raise ShapeError(f"{name}: expected shape {tuple(logits.shape)}, got {tuple(t.shape)}")
    members = [int(k) for k in members if bool(supervised[int(k)].any())]
    if not members:
        return logits.sum() * 0.0
    mask = supervised[members].all(dim=0).to(torch.float32)
    t = targets[members].to(torch.float32).amax(dim=0) * mask
    if not bool((t > 0).any()):
        return logits.sum() * 0.0
    p = torch.sigmoid(logits[members].float()).sum(dim=0).clamp(max=1.0) * mask
    inter = (p * t).sum()
    return 1.0 - inter / (p + t - p * t).sum().clamp(min=1e-6)


def bce_loss(logits, targets, supervised):
    """Return the mean binary cross-entropy (a scalar) over the supervised entries (shapes as `focal_loss`)."""
    return focal_loss(logits, targets, supervised, gamma=0.0, alpha=0.5, normalise="supervised") * 2.0


SEG_LOSSES = {"focal": focal_loss, "bce": bce_loss}
