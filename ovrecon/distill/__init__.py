"""BAGD: distil BAGS teachers into a camera-only open-vocabulary student (GaussianLSS-style).

Modules (one-way imports: splat <- distill <- cli):

- `gaussians`: closed-form KL divergences of 3D Gaussians and the symmetric BAGD term;
- `lifting`: depth distribution per feature pixel -> one ego-frame Gaussian per pixel;
- `targets`: the teacher's top-K Gaussians per BEV cell (rendered with `ovrecon.splat.rasterize`);
- `student`: the network (backbone, heads, BEV splat, multi-scale decoder, open-vocabulary head);
- `data`: images at the student's size, BEV targets under the open-vocabulary protocol;
- `losses`: focal / BCE segmentation on the cosine logits;
- `train`: `distill()` (``ovrecon distill``); `predict`: `predict_scene()` (``ovrecon predict``).
"""
