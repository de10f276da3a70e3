"""The open-vocabulary protocol of the training targets (novel GT never read), input images, raster resampling, losses."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.bev.rasterize import BEVRaster, rasterize_annotations  # noqa: E402
from ovrecon.distill.data import load_student_input, resample_raster, training_targets  # noqa: E402
from ovrecon.distill.losses import bce_loss, focal_loss, group_iou_loss, soft_iou_loss  # noqa: E402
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


def test_group_iou_loss_takes_the_exclusive_classes_summed_probability_as_one_class():
    import torch

    g = torch.Generator().manual_seed(7)
    logits = torch.randn(4, 5, 5, generator=g)
    target = (torch.rand(4, 5, 5, generator=g) > 0.7).float()
    sup = torch.rand(4, 5, 5, generator=g) > 0.2
    sup[3] = False  # a member without supervision in the sample (group I's novel classes) is left out
    inter = union = 0.0
    for i in range(5):
        for j in range(5):
            if sup[0, i, j] and sup[2, i, j]:
                p = min(1.0, float(torch.sigmoid(logits[0, i, j]) + torch.sigmoid(logits[2, i, j])))
                t = max(float(target[0, i, j]), float(target[2, i, j]))
                inter += p * t
                union += p + t - p * t
    assert abs(float(group_iou_loss(logits, target, sup, [0, 2, 3])) - (1.0 - inter / union)) < 1e-6
    # split evidence is whole evidence: car 0.5 + truck 0.5 on a vehicle cell is a perfect group score
    half = torch.zeros(2, 3, 3)
    both = torch.zeros(2, 3, 3)
    both[0, 1, 1] = 1.0
    assert float(group_iou_loss(torch.where(both.amax(0) > 0, half, -30.0), both, both >= 0, [0, 1])) < 1e-6
    assert float(group_iou_loss(logits, torch.zeros_like(target), sup, [0, 2])) == 0.0
    assert float(group_iou_loss(logits, target, sup, [3])) == 0.0
    with pytest.raises(ShapeError, match=r"supervised: expected shape \(4, 5, 5\), got \(5, 5\)"):
        group_iou_loss(logits, target, sup[0], [0, 2])


def test_exclusive_decoding_labels_a_cell_with_one_of_its_classes_where_their_sum_reaches_the_threshold():
    from ovrecon.distill.predict import decode_labels

    classes = ["pedestrian", "truck", "car", "bus"]
    vehicles = ("car", "truck", "bus", "trailer")  # order and classes absent from `classes` do not matter
    probs = np.zeros((4, 1, 5), np.float32)
    probs[[1, 2], 0, 0] = 0.25, 0.3   # split: a car (0.55 >= 0.5), where each alone is below
    probs[[1, 2], 0, 1] = 0.55, 0.6   # both above: only the more probable, the car
    probs[3, 0, 2] = 0.45             # alone and below: nothing
    probs[[0, 2], 0, 3] = 0.4, 0.4    # a pedestrian is not exclusive with the car: 0.8 labels neither
    probs[[1, 3], 0, 4] = 0.3, 0.3    # a tie goes to the first in channel order, the truck
    got = decode_labels(probs, classes, 0.5, vehicles)
    want = np.zeros_like(got)
    want[2, 0, 0] = want[2, 0, 1] = want[1, 0, 4] = 1
    assert np.array_equal(got, want)
    # the group's sum has its own threshold where given: at 0.6 the split cell (0.55) is nothing
    high = decode_labels(probs, classes, 0.5, vehicles, group_threshold=0.6)
    assert np.array_equal(high, np.where(np.arange(5) == 0, 0, want).astype(np.uint8))
    assert np.array_equal(decode_labels(probs, classes, 0.35, vehicles, group_threshold=0.5)[0], [[0, 0, 0, 1, 0]])
    assert np.array_equal(decode_labels(probs, classes, 0.5, ()), (probs >= 0.5).astype(np.uint8))
    assert np.array_equal(decode_labels(probs, classes, 0.5, ("car",)), (probs >= 0.5).astype(np.uint8))
