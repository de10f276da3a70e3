"""Student speed and memory: inference FPS at 224x480 on one CPU core (and on CUDA where present), train s/iter.

    python benchmarks/bench_student.py [--image-size 224x480] [--repeats 3] [--train-size 64x128] [--skip-uniform]

The student's splat cost depends on how peaked its depth distributions are (a Gaussian's BEV
footprint grows with Var[d]), so inference is timed for two depth heads of the same network:

- **uniform**: random init, depth softmax ~uniform over 1-61 m (sigma ~17 m along each ray; every
  pixel Gaussian covers most of the grid): the worst case;
- **peaked**: the depth head's bias set to a one-bin-wide bump at ~20 m (sigma ~1 bin), as a
  trained student's distributions are; the rest of the network unchanged.

Reported: FPS (median of ``--repeats`` forward passes of one six-camera sample, torch threads =
1), parameters (count, MiB float32), activation memory (sum of every module output and of the
lifted Gaussians and BEV splat of one pass: an upper bound without buffer reuse) and the peak
RSS growth during the pass; the BEV splat's rasterizer (backend "auto", as the student uses) against the dense reference renderer
on the same Gaussians at a small size (ratio); and training seconds per iteration at
``--train-size`` on the 100 x 100 grid (the ablation's setting). CUDA: the same on the GPU when
torch sees one (`torch.cuda.max_memory_allocated`), else skipped with a note.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def rig(width: int, height: int):
    from ovrecon.dataset import open_dataset

    sample = open_dataset(ROOT / "data_samples").scene("synth-0001").samples[0]
    return sample, [sample.cameras[c].camera.scaled(width, height) for c in sample.cameras]


def make_student(height, width, peaked: bool, device="cpu", bev_resolution=0.5):
    import torch

    from ovrecon.distill.student import Student, StudentConfig

    torch.manual_seed(0)
    st = Student(StudentConfig(image_width=width, image_height=height, bev_resolution=bev_resolution), device).eval()
    if peaked:
        B = st.config.depth_bins
        with torch.no_grad():
            bins = torch.arange(B, dtype=torch.float32)
            st.module["heads"].bias[:B] = -0.5 * ((bins - 20) / 1.0) ** 2 * 4  # a bump ~1 bin wide at bin 20
            st.module["heads"].weight[:B] *= 0.01
    return st


def activation_bytes(student, images, cams, emb) -> tuple[int, int]:
    """Return (sum of module outputs + lifted Gaussians + splat, in bytes; Gaussians kept) of one forward pass."""
    import torch

    total = [0]

    def hook(_m, _i, out):
        if isinstance(out, torch.Tensor):
            total[0] += out.numel() * out.element_size()

    handles = [m.register_forward_hook(hook) for m in student.module.modules() if not list(m.children())]
    with torch.no_grad():
        out = student(images, cams, emb)
    for h in handles:
        h.remove()
    g = out.gaussians
    for t in (g.means, g.covariances, g.quats, g.log_scales, g.opacity_logits, g.features, out.bev_features, out.logits):
        total[0] += t.numel() * t.element_size()
    return total[0], int(g.means.shape[0])


def time_forward(student, images, cams, emb, repeats: int, sync=lambda: None) -> list[float]:
    import torch

    times = []
    with torch.no_grad():
        for _ in range(repeats):
            sync()
            t0 = time.perf_counter()
            student(images, cams, emb)
            sync()
            times.append(time.perf_counter() - t0)
    return times


def splat_vs_dense(student, images, cams):
    """Return (fast s, dense s, pairs) of the BEV splat of one pass' Gaussians (fwd + bwd) on the student's grid."""
    import torch

    from ovrecon.distill.lifting import lift, pixel_rays
    from ovrecon.splat.projection import BEVCamera
    from ovrecon.splat.rasterize import RasterConfig, rasterize_bev, rasterize_dense

    cfg = student.config
    with torch.no_grad():
        feats = student.module["heads"](student.module["backbone"](images))
    B, C = cfg.depth_bins, cfg.feature_channels
    rays = pixel_rays(cams, feats.shape[-2], feats.shape[-1])
    bev = BEVCamera(cfg.bev_half_extent, cfg.bev_resolution)
    out = []
    for fn in (lambda *a: rasterize_bev(*a, bev, RasterConfig(backend="auto")), lambda *a: rasterize_dense(*a, bev)):
        f = feats.clone().requires_grad_(True)
        g = lift(f[:, :B], f[:, B:B + C], f[:, B + C], rays, student.bins)
        t0 = time.perf_counter()
        r = fn(g.means, g.quats, g.log_scales, g.opacity_logits, g.features)
        (r.features.sum() + r.alpha.sum()).backward()
        out.append(time.perf_counter() - t0)
    return out[0], out[1], int(g.means.shape[0]) * bev.size ** 2


def train_seconds(height, width, steps: int = 3) -> float:
    import torch

    from ovrecon.distill.losses import focal_loss

    st = make_student(height, width, peaked=False, bev_resolution=1.0).train()
    _, cams = rig(width, height)
    images = torch.rand(6, 3, height, width)
    emb = torch.nn.functional.normalize(torch.randn(8, st.config.embed_dim), dim=1)
    opt = torch.optim.AdamW(st.parameters(), lr=3e-4, weight_decay=1e-7)
    S = st.config.bev_size
    target = torch.zeros(8, S, S)
    target[0, 40:50, 45:55] = 1
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        out = st(images, cams, emb)
        loss = focal_loss(out.logits, target, torch.ones_like(target, dtype=torch.bool))
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--image-size", default="224x480")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--train-size", default="64x128")
    ap.add_argument("--skip-uniform", action="store_true", help="Time only the peaked depth head (the uniform one is slow).")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    h, w = (int(v) for v in args.image_size.split("x"))
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    _, cams = rig(w, h)
    images = torch.rand(6, 3, h, w)
    for peaked in ((True,) if args.skip_uniform else (True, False)):
        st = make_student(h, w, peaked)
        emb = torch.nn.functional.normalize(torch.randn(8, st.config.embed_dim), dim=1)
        params = sum(p.numel() for p in st.parameters())
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        act, kept = activation_bytes(st, images, cams, emb)
        rss = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
        times = time_forward(st, images, cams, emb, args.repeats if peaked else 1)
        med = statistics.median(times)
        print(f"[cpu, 1 thread, {h}x{w}, depth {'peaked' if peaked else 'uniform'}] {1 / med:.3f} FPS "
              f"({med:.3f} s median of {len(times)}), {kept} pixel Gaussians, params {params} "
              f"({params * 4 / 2 ** 20:.2f} MiB), activations {act / 2 ** 20:.1f} MiB (sum of outputs), "
              f"peak RSS growth {rss:.1f} MiB")
    st = make_student(64, 128, peaked=False, bev_resolution=1.0)
    _, small = rig(128, 64)
    fast, dense, pairs = splat_vs_dense(st, torch.rand(6, 3, 64, 128), small)
    print(f"[splat fwd+bwd, 64x128 input, 100x100 grid, uniform depth] fast {fast:.3f} s, dense reference "
          f"{dense:.3f} s: {dense / fast:.1f}x ({pairs:.2e} Gaussian-cell pairs)")
    th, tw = (int(v) for v in args.train_size.split("x"))
    print(f"[train, cpu, 1 thread, {th}x{tw}, 100x100 grid, random init] {train_seconds(th, tw):.2f} s/iter (median of 3)")
    if torch.cuda.is_available():
        dev = "cuda"
        st = make_student(h, w, peaked=True, device=dev)
        emb = torch.nn.functional.normalize(torch.randn(8, st.config.embed_dim, device=dev), dim=1)
        cams_c = cams
        from ovrecon.splat.rasterize import RasterConfig

        imgs = images.to(dev)
        torch.cuda.reset_peak_memory_stats()
        with torch.no_grad():
            st(imgs, cams_c, emb, RasterConfig(backend="auto"))
        times = []
        with torch.no_grad():
            for _ in range(max(3, args.repeats)):
                torch.cuda.synchronize()
                t0 = time.perf_counter()
                st(imgs, cams_c, emb, RasterConfig(backend="auto"))
                torch.cuda.synchronize()
                times.append(time.perf_counter() - t0)
        print(f"[cuda, {h}x{w}, depth peaked] {1 / statistics.median(times):.1f} FPS, peak allocated "
              f"{torch.cuda.max_memory_allocated() / 2 ** 20:.1f} MiB")
    else:
        print("[cuda] skipped: torch sees no CUDA device on this machine (the path runs with RasterConfig(backend='auto'))")


if __name__ == "__main__":
    main()
