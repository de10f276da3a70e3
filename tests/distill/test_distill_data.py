"""The open-vocabulary protocol of the training targets (novel GT never read), input images, raster resampling, losses."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.bev.rasterize import BEVRaster, rasterize_annotations  # noqa: E402
from ovrecon.distill.data import load_student_input, resample_raster, training_targets  # noqa: E402
from ovrecon.distill.losses import bce_loss, focal_loss, soft_iou_loss  # noqa: E402
from ovrecon.errors import InvalidValueError, ShapeError  # noqa: E402
from ovrecon.geometry import BEVGrid  # noqa: E402

CLASSES = ["car", "pedestrian", "truck", "bus"]
BASE = ["car", "pedestrian"]


@pytest.fixture(scope="module")
def sample(data_samples):
    from ovrecon.dataset import open_dataset

    scene = open_dataset(data_samples).scene("synth-0001")
    # a keyframe with GT of a base and of a novel class
    return next(s for s in scene.samples if {"car", "truck"} <= {a.detection_class for a in s.annotations})


def test_base_from_gt_novel_only_from_pseudo_labels(sample):
    grid = BEVGrid()
    gt = rasterize_annotations(sample.annotations, CLASSES, grid)
    assert gt.channel("truck").any()  # the GT holds a truck ...
    tgt, sup = training_targets(sample, CLASSES, BASE, grid, pseudo=None)
    assert np.array_equal(tgt[0], gt.channel("car")) and np.array_equal(tgt[1], gt.channel("pedestrian"))
    assert not sup[2].any() and not tgt[2].any()  # ... but without pseudo-labels the truck channel is unsupervised
    # pseudo-labels that disagree with GT are what the novel channels learn
    labels = np.zeros((2, 200, 200), np.uint8)
    labels[0, 10:20, 30:40] = 1
    pseudo = BEVRaster(labels, np.zeros((200, 200), np.int32), np.zeros((200, 200), np.uint8), ("truck", "bus"), grid)
    tgt, sup = training_targets(sample, CLASSES, BASE, grid, pseudo=pseudo)
    assert np.array_equal(tgt[2], labels[0]) and sup[2].all() and not tgt[3].any() and sup[3].all()
    # base cells covered only by low-visibility base boxes are ignored, as in evaluation
    low = [a for a in sample.annotations if a.detection_class in BASE and a.visibility < 2]
    if low:
        r = rasterize_annotations(low, BASE, grid)
        assert not sup[0][r.visibility > 0].all()
    with pytest.raises(InvalidValueError, match="have no class 'bus'"):
        training_targets(sample, CLASSES, BASE, grid, pseudo=BEVRaster(labels[:1], pseudo.instance, pseudo.visibility,
                                                                       ("truck",), grid))


def test_targets_on_a_coarser_student_grid(sample):
    fine, coarse = BEVGrid(), BEVGrid(50.0, 1.0)
    tgt, _ = training_targets(sample, CLASSES, BASE, coarse)
    direct = rasterize_annotations([a for a in sample.annotations if a.detection_class in BASE], BASE, coarse)
    assert tgt.shape == (4, 100, 100) and np.array_equal(tgt[0], direct.channel("car"))
    # resampling a fine raster to the coarse grid takes the fine cell at each coarse centre
    ch = rasterize_annotations(sample.annotations, CLASSES, fine).channel("truck")
    res = resample_raster(ch, fine, coarse)
    assert res.shape == (100, 100) and np.array_equal(res, ch[1::2, 1::2])


def test_student_input_resizes_and_scales_cameras(sample):
    inp = load_student_input(sample, 64, 32)
    assert inp.images.shape == (6, 3, 32, 64) and 0 <= float(inp.images.min()) and float(inp.images.max()) <= 1
    cam = sample.cameras["CAM_FRONT"].camera
    front = [c for c in inp.cameras if c.name == cam.name][0]
    assert np.allclose(front.K[0], cam.K[0] * 64 / cam.width) and (front.width, front.height) == (64, 32)


def ce0(logits):
    return -torch.log(1 - torch.sigmoid(logits))


def test_focal_normalises_by_positives_and_bce_averages_over_supervised_entries():
    logits = torch.tensor([[[2.0, -1.0], [0.5, 3.0]]])
    target = torch.tensor([[[1.0, 0.0], [1.0, 0.0]]])
    sup = torch.tensor([[[True, True], [False, True]]])
    p = torch.sigmoid(logits)
    ce = -(target * torch.log(p) + (1 - target) * torch.log(1 - p))
    pt = torch.where(target > 0, p, 1 - p)
    at = torch.where(target > 0, torch.tensor(0.25), torch.tensor(0.75))
    per = at * ce * (1 - pt) ** 2
    assert torch.allclose(focal_loss(logits, target, sup), per[sup].sum() / 1)  # one supervised positive
    assert torch.allclose(focal_loss(logits, target, sup, normalise="supervised"), per[sup].mean())
    none = torch.zeros_like(target)
    assert torch.allclose(focal_loss(logits, none, sup), (0.75 * ce0(logits) * torch.sigmoid(logits) ** 2)[sup].sum())
    assert torch.allclose(bce_loss(logits, target, sup), ce[sup].mean())
    with pytest.raises(ShapeError, match=r"supervised: expected shape \(1, 2, 2\), got \(2, 2\)"):
        focal_loss(logits, target, sup[0])


def test_soft_iou_loss_against_a_cell_by_cell_reference():
    import torch

    g = torch.Generator().manual_seed(5)
    logits = torch.randn(3, 6, 6, generator=g)
    target = (torch.rand(3, 6, 6, generator=g) > 0.7).float()
    target[2] = 0  # a class with no positive gives no term
    sup = torch.rand(3, 6, 6, generator=g) > 0.2
    terms = []
    for k in range(2):
        inter = union = 0.0
        for i in range(6):
            for j in range(6):
                if sup[k, i, j]:
                    p, t = float(torch.sigmoid(logits[k, i, j])), float(target[k, i, j])
                    inter += p * t
                    union += p + t - p * t
        terms.append(1.0 - inter / union)
    assert abs(float(soft_iou_loss(logits, target, sup)) - sum(terms) / 2) < 1e-6
    perfect = torch.where(target > 0, 30.0, -30.0)
    assert float(soft_iou_loss(perfect, target, sup)) < 1e-6
    assert float(soft_iou_loss(logits, torch.zeros_like(target), sup)) == 0.0
    with pytest.raises(ShapeError, match=r"targets: expected shape \(3, 6, 6\), got \(6, 6\)"):
        soft_iou_loss(logits, target[0], sup)
