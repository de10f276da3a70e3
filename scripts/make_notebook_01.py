import nbformat as nbf

cells = []
md = lambda s: cells.append(nbf.v4.new_markdown_cell(s))
code = lambda s: cells.append(nbf.v4.new_code_cell(s))

md("""# Label a scene with ovrecon

This notebook runs the PBL pipeline of OVBEVSeg on one keyframe through the Python API:
class-agnostic 3D proposals from the LiDAR, their views in the six cameras (with occlusion),
box-prompted masks, mask-box pruning, open-vocabulary naming, and the BEV label raster,
compared with the ground truth of the bundled synthetic scene (`data_samples/`).""")
code("""import os
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ovrecon.dataset import open_dataset

root = Path(os.environ.get("OVRECON_DATAROOT", "../data_samples"))
dataset = open_dataset(root)
scene_name = dataset.default_scene()
scene = dataset.scene(scene_name)
sample = scene.samples[0]
print(scene_name, len(scene.samples), "keyframes;", len(sample.annotations), "GT boxes in the first")""")
md("## 1. Class-agnostic proposals from the LiDAR (UNION-style clustering)")
code("""from ovrecon.proposals import propose_sample
from ovrecon.proposals.config import ClusterConfig

proposals = propose_sample(sample, ClusterConfig(nsweeps=2))
print(len(proposals), "proposals")""")
md("## 2. Views, masks, pruning and names")
code("""from ovrecon.pipeline.config import LabelConfig
from ovrecon.pipeline.label import label_sample, load_image
from ovrecon.pipeline.scene import build_models

config = LabelConfig()  # grabcut masks, size-prior names: no weights needed
segmenter, classifier, vocab = build_models(config)
labels = label_sample(sample, proposals, segmenter, classifier, vocab, config)
print(labels.counts)
print({b.label for b in labels.boxes})""")
md("## 3. Camera overlays: projected boxes, kept masks and labels")
code("""from ovrecon.bev.export import class_colour

channels = list(sample.cameras)
fig, axes = plt.subplots(2, 3, figsize=(18, 7))
for ax, channel in zip(axes.ravel(), channels):
    image = load_image(sample.cameras[channel].path).astype(float) / 255
    camera = sample.camera(channel).scaled(image.shape[1], image.shape[0])
    ids = labels.masks[channel]
    if ids.shape != image.shape[:2]:
        from PIL import Image
        ids = np.asarray(Image.fromarray(ids).resize(image.shape[1::-1], Image.NEAREST))
    overlay = image.copy()
    for k, box in enumerate(labels.boxes):
        colour = np.array(class_colour(box.label)) / 255
        overlay[ids == k + 1] = 0.5 * overlay[ids == k + 1] + 0.5 * colour
        proj = camera.project_box(box.box)
        view = labels.views[k]  # None: a box only the LiDAR sees (no camera view, no mask)
        if proj.visible and view is not None and view.channel == channel:
            hull = np.vstack([proj.hull, proj.hull[:1]])
            ax.plot(hull[:, 0], hull[:, 1], color=colour, lw=1)
            ax.text(*proj.hull.min(0), box.label, color="white", fontsize=7, backgroundcolor=colour)
    ax.imshow(np.clip(overlay, 0, 1))
    ax.set_title(channel)
    ax.set_xlim(0, image.shape[1]); ax.set_ylim(image.shape[0], 0); ax.axis("off")
plt.tight_layout()""")
md("## 4. The BEV label raster against the ground truth")
code("""from ovrecon.bev.export import preview_image
from ovrecon.bev.rasterize import rasterize_annotations, rasterize_labeled_boxes

pseudo = rasterize_labeled_boxes(labels.boxes, vocab.names)
gt = rasterize_annotations(sample.annotations, vocab.names)
fig, axes = plt.subplots(1, 2, figsize=(12, 6))
for ax, raster, title in zip(axes, (pseudo, gt), ("pseudo-labels", "ground truth")):
    ax.imshow(preview_image(raster)); ax.set_title(title); ax.axis("off")
vehicles = ["car", "truck", "bus", "trailer", "construction_vehicle"]
p, g = pseudo.union(vehicles), gt.union(vehicles)
print(f"class-agnostic vehicle BEV IoU on this keyframe: {100 * (p & g).sum() / max(1, (p | g).sum()):.1f} %")""")

nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
nbf.write(nb, "notebooks/01_label_a_scene.ipynb")
