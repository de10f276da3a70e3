"""Student speed and memory: inference FPS on 1 and 2 CPU threads (and on CUDA where present), peak memory, parameters, train s/iter.

    python benchmarks/bench_student.py [--image-size 224x480] [--train-size 128x352] [--repeats 3]
        [--threads 1,2] [--backbone residual] [--skip-uniform] [--train-steps 3] [--cuda-steps 20] [--json PATH]

Two settings of the default student (`StudentConfig()`: "residual" backbone, C = 32 BEV
features, 32-channel decoder, 384-d head), six cameras of the bundled sample's rig, random images:

- **paper**: ``--image-size`` (224 x 480) on the 0.5 m grid (200 x 200), the paper's setting;
- **cpu**: ``--train-size`` (the CLI's CPU training default, 128 x 352) on its 1.0 m grid (100 x 100).

The splat cost depends on how peaked the depth distributions are (a pixel Gaussian's BEV
footprint grows with Var[d]), so inference is timed for three depth heads of the same network:

- **init**: the student as built (the depth bias is `initial_depth_logits`, a bump ~3 bins wide
  at 15 m: sigma ~3 m along each ray), what the first training steps see;
- **peaked**: the depth bias set to a bump ~1 bin wide at bin 20 and the depth weights scaled by
  0.01, as a trained student's distributions are: the inference case;
- **uniform** (skipped with ``--skip-uniform``): depth bias 0, softmax ~uniform over 1-61 m
  (sigma ~17 m; every pixel Gaussian covers most of the grid): the worst case.

Reported:

- inference FPS: median of ``--repeats`` forward passes of one six-camera sample after one
  warm-up pass, for each torch thread count of ``--threads`` (`torch.set_num_threads`; the
  compiled splat uses the same count); the uniform head is timed once, without warm-up;
- memory: the peak RSS growth of the first forward pass in a fresh process (1 thread; VmHWM
  of /proc/self/status, reset to the current RSS just before the pass through
  ``/proc/self/clear_refs``; it includes one-time allocations of a first call), and the activations
  (sum of every module output, the lifted Gaussians and the BEV splat of one pass: an upper bound
  without buffer reuse);
- parameters (count and MiB float32) of the "residual" and "tiny" backbones' students;
- the BEV splat's rasterizer (backend "auto", as the student uses) against the dense reference
  renderer, fwd + bwd on the same Gaussians (64 x 128 input, 100 x 100 grid, uniform depth);
- training seconds per iteration (forward + focal and depth losses on random targets + backward
  + AdamW step) in the cpu setting, median of ``--train-steps`` after one warm-up step, per thread count;
- CUDA, when torch sees a device: FPS (median of max(10, repeats)), peak allocated memory during
  a pass (`torch.cuda.max_memory_allocated`) and a short training run (``--cuda-steps`` after
  two warm-up steps, float32 and `torch.autocast` float16 + `GradScaler`) in both settings;
  else one line says it was skipped.

A markdown table of all figures ends the output; ``--json PATH`` also writes them to a file.
CPU figures depend on the machine's load: the load average is printed and recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the CLI's training defaults (cli/distill.py)

DEPTH_HEADS = ("init", "peaked", "uniform")
CUDA_WARMUP_STEPS = 2


@dataclass(frozen=True)
class Setting:
    """An input size and BEV grid of the student."""

    name: str
    height: int
    width: int
    bev_resolution: float

    @property
    def label(self) -> str:
        cells = int(round(100 / self.bev_resolution))
        return f"{self.height}x{self.width}, {self.bev_resolution:.1f} m ({cells}x{cells})"


def parse_size(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def rig(width: int, height: int):
    from ovrecon.dataset import open_dataset

    sample = open_dataset(ROOT / "data_samples").scene("synth-0001").samples[0]
    return sample, [sample.cameras[c].camera.scaled(width, height) for c in sample.cameras]


def make_student(setting: Setting, depth: str = "init", device="cpu", backbone: str = "residual"):
    """Return a seeded `Student` of `setting` in eval mode with the depth head `depth` (see the module docstring)."""
    import torch

    from ovrecon.distill.student import Student, StudentConfig

    torch.manual_seed(0)
    cfg = StudentConfig(image_width=setting.width, image_height=setting.height,
                        bev_resolution=setting.bev_resolution, backbone=backbone)
    st = Student(cfg, device).eval()
    B = cfg.depth_bins
    with torch.no_grad():
        if depth == "peaked":
            bins = torch.arange(B, dtype=torch.float32, device=st.device)
            st.module["heads"].bias[:B] = -0.5 * ((bins - 20) / 1.0) ** 2 * 4  # a bump ~1 bin wide at bin 20
            st.module["heads"].weight[:B] *= 0.01
        elif depth == "uniform":
            st.module["heads"].bias[:B] = 0.0
        elif depth != "init":
            raise ValueError(f"depth head: expected one of {DEPTH_HEADS}, got {depth!r}")
    return st


def inputs(student, device="cpu"):
    """Return (images [6, 3, H, W], cameras, text embeddings [8, E]) for `student`, seeded."""
    import torch

    cfg = student.config
    _, cams = rig(cfg.image_width, cfg.image_height)
    g = torch.Generator().manual_seed(1)
    images = torch.rand(len(cams), 3, cfg.image_height, cfg.image_width, generator=g).to(device)
    emb = torch.nn.functional.normalize(torch.randn(8, cfg.embed_dim, generator=g), dim=1).to(device)
    return images, cams, emb


def splat_backend(device: str) -> str:
    """Return the backend that ``RasterConfig(backend="auto")`` picks for tensors on `device`."""
    if device == "cuda":
        try:
            import gsplat  # noqa: F401
        except ImportError:
            return "torch"
        return "gsplat"
    from ovrecon.splat.composite_cpp import kernel_status

    return "cpp" if kernel_status().available else "torch"


def parameter_counts(backbone: str) -> dict:
    """Return {"backbone", "parameters", "backbone_parameters", "mib_float32"} of the default student with `backbone`."""
    from ovrecon.distill.student import Student, StudentConfig

    st = Student(StudentConfig(backbone=backbone))
    total = sum(p.numel() for p in st.parameters())
    return {"backbone": backbone, "parameters": total,
            "backbone_parameters": sum(p.numel() for p in st.module["backbone"].parameters()),
            "mib_float32": total * 4 / 2 ** 20}


def activation_bytes(student, images, cams, emb) -> tuple[int, int]:
    """Return (sum of module outputs + lifted Gaussians + splat, in bytes; Gaussians kept) of one forward pass."""
    import torch

    total = [0]

    def hook(_m, _i, out):
        if isinstance(out, torch.Tensor):
            total[0] += out.numel() * out.element_size()

    handles = [m.register_forward_hook(hook) for m in student.module.modules() if not list(m.children())]
    try:
        with torch.no_grad():
            out = student(images, cams, emb)
    finally:
        for h in handles:
            h.remove()
    g = out.gaussians
    for t in (g.means, g.covariances, g.quats, g.log_scales, g.opacity_logits, g.features, out.bev_features, out.logits):
        total[0] += t.numel() * t.element_size()
    return total[0], int(g.means.shape[0])


def depth_sigma_m(student, images, cams, emb) -> float:
    """Return the median standard deviation (m) of the depth distributions of one pass."""
    import torch

    with torch.no_grad():
        p = torch.softmax(student(images, cams, emb).depth_logits.float(), dim=1)
    d = student.bins[None, :, None, None]
    var = (p * d ** 2).sum(1) - (p * d).sum(1) ** 2
    return float(var.clamp(min=0).sqrt().median())


def time_forward(student, images, cams, emb, repeats: int, warmup: int = 1, sync=lambda: None) -> list[float]:
    """Return the wall times (s) of `repeats` forward passes after `warmup` untimed ones."""
    import torch

    times = []
    with torch.no_grad():
        for i in range(warmup + repeats):
            sync()
            t0 = time.perf_counter()
            student(images, cams, emb)
            sync()
            if i >= warmup:
                times.append(time.perf_counter() - t0)
    return times


def peak_rss_of_pass(setting: Setting, depth: str, backbone: str) -> dict:
    """Return the peak RSS (MiB) and its growth during the first forward pass of this process (run in a fresh one)."""
    import torch

    torch.set_num_threads(1)
    st = make_student(setting, depth, backbone=backbone)
    images, cams, emb = inputs(st)
    reset = reset_peak_rss()
    before = rss_kib("VmRSS" if reset else "VmHWM")
    with torch.no_grad():
        st(images, cams, emb)
    after = rss_kib("VmHWM")
    return {"rss_growth_mib": (after - before) / 1024, "peak_rss_mib": after / 1024, "peak_reset": reset}


def rss_kib(field: str) -> int:
    """Return this process' VmRSS (current) or VmHWM (peak) in KiB; `resource.getrusage` where /proc is missing.

    /proc/self/status, not ``ru_maxrss``: after the spawn's fork + exec, ``ru_maxrss`` keeps the
    parent's resident size at the fork, which hides the child's own peak.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux


def reset_peak_rss() -> bool:
    """Reset this process' peak RSS to its current RSS (Linux ``/proc/self/clear_refs``); False where that is refused.

    Without the reset the growth is a lower bound: a peak from before the pass (imports) hides
    the part of the pass below it.
    """
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def in_fresh_process(fn, *args):
    """Return fn(*args) computed in a new interpreter (spawned), so its peak RSS is its own."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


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


def train_seconds(setting: Setting, steps: int, warmup: int = 1, device: str = "cpu", amp: bool = False,
                  backbone: str = "residual") -> dict:
    """Return {"s_iter" (median of `steps` timed steps), "steps", "peak_mib" (CUDA only)} of training the student as built.

    A step: forward of one six-camera sample, focal loss on random BEV targets + depth
    cross-entropy on random bins, backward, AdamW. With `amp`, the forward runs under
    `torch.autocast` (float16 on CUDA, bfloat16 on CPU) and the loss is scaled by a `GradScaler`
    (enabled on CUDA only), as `ovrecon.distill.train` does.
    """
    import torch

    from ovrecon.distill.losses import depth_loss, focal_loss

    st = make_student(setting, "init", device, backbone).train()
    images, cams, emb = inputs(st, device)
    g = torch.Generator().manual_seed(2)
    S, K = st.config.bev_size, emb.shape[0]
    target = (torch.rand(K, S, S, generator=g) < 0.05).float().to(device)
    supervised = torch.ones(K, S, S, dtype=torch.bool, device=device)
    with torch.no_grad():
        h, w = st(images, cams, emb).depth_logits.shape[-2:]
    depth_target = torch.randint(-1, st.config.depth_bins, (len(cams), h, w), generator=g).to(device)
    opt = torch.optim.AdamW(st.parameters(), lr=3e-4, weight_decay=1e-7)
    scaler = torch.amp.GradScaler("cuda", enabled=amp and device == "cuda")
    amp_dtype = torch.float16 if device == "cuda" else torch.bfloat16
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    times = []
    for i in range(warmup + steps):
        sync()
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device, dtype=amp_dtype, enabled=amp):
            out = st(images, cams, emb)
        loss = focal_loss(out.logits, target, supervised) + depth_loss(out.depth_logits, depth_target)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
        sync()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
    if not torch.isfinite(loss):
        raise RuntimeError(f"training benchmark: non-finite loss {float(loss)}")
    return {"s_iter": statistics.median(times), "steps": len(times),
            "peak_mib": torch.cuda.max_memory_allocated() / 2 ** 20 if device == "cuda" else None}


def cpu_inference(settings, depths, threads, args) -> list[dict]:
    """Return one record per (setting, depth head, thread count) of CPU inference (FPS, memory)."""
    import torch

    rows = []
    for s in settings:
        for depth in depths:
            st = make_student(s, depth, backbone=args.backbone)
            images, cams, emb = inputs(st)
            torch.set_num_threads(1)
            act, kept = activation_bytes(st, images, cams, emb)
            sigma = depth_sigma_m(st, images, cams, emb)
            mem = in_fresh_process(peak_rss_of_pass, s, depth, args.backbone)
            for n in threads:
                torch.set_num_threads(n)
                slow = depth == "uniform"
                times = time_forward(st, images, cams, emb, 1 if slow else args.repeats, warmup=0 if slow else 1)
                med = statistics.median(times)
                row = {"setting": s.name, "input": f"{s.height}x{s.width}", "bev_resolution_m": s.bev_resolution,
                       "bev_size": st.config.bev_size, "backbone": args.backbone, "depth_head": depth,
                       "depth_sigma_m": sigma, "device": "cpu", "threads": torch.get_num_threads(), "fps": 1 / med,
                       "s_frame": med, "runs": len(times), "pixel_gaussians": kept, "activations_mib": act / 2 ** 20,
                       "memory_mib": mem["rss_growth_mib"], "memory_kind": "peak RSS growth (fresh process, 1 thread)",
                       "peak_rss_mib": mem["peak_rss_mib"], "peak_rss_reset": mem["peak_reset"]}
                rows.append(row)
                print(f"[cpu, {row['threads']} thread(s), {s.label}, depth {depth} (sigma {sigma:.1f} m)] "
                      f"{row['fps']:.3f} FPS ({med:.3f} s median of {len(times)}), {kept} pixel Gaussians, "
                      f"activations {row['activations_mib']:.1f} MiB (sum of outputs), peak RSS growth "
                      f"{row['memory_mib']:.1f} MiB (peak RSS {row['peak_rss_mib']:.0f} MiB)", flush=True)
    return rows


def cuda_figures(settings, depths, args) -> tuple[list[dict], list[dict]]:
    """Return (inference records, training records) on the GPU."""
    import torch

    sync = torch.cuda.synchronize
    infer, train = [], []
    for s in settings:
        for depth in depths:
            st = make_student(s, depth, "cuda", args.backbone)
            images, cams, emb = inputs(st, "cuda")
            times = time_forward(st, images, cams, emb, max(10, args.repeats), warmup=2, sync=sync)
            sync()
            base = torch.cuda.memory_allocated()
            torch.cuda.reset_peak_memory_stats()
            with torch.no_grad():
                out = st(images, cams, emb)
            sync()
            peak = torch.cuda.max_memory_allocated()
            med = statistics.median(times)
            row = {"setting": s.name, "input": f"{s.height}x{s.width}", "bev_resolution_m": s.bev_resolution,
                   "bev_size": st.config.bev_size, "backbone": args.backbone, "depth_head": depth, "device": "cuda",
                   "threads": None, "fps": 1 / med, "s_frame": med, "runs": len(times),
                   "pixel_gaussians": int(out.gaussians.means.shape[0]), "memory_mib": (peak - base) / 2 ** 20,
                   "memory_kind": "max_memory_allocated growth during a pass", "peak_allocated_mib": peak / 2 ** 20}
            infer.append(row)
            print(f"[cuda, {s.label}, depth {depth}] {row['fps']:.1f} FPS ({med * 1e3:.1f} ms median of {len(times)}), "
                  f"peak allocated {row['peak_allocated_mib']:.1f} MiB (+{row['memory_mib']:.1f} MiB during the pass)",
                  flush=True)
            del st, images, out
            torch.cuda.empty_cache()
        for amp in (False, True):
            r = train_seconds(s, args.cuda_steps, CUDA_WARMUP_STEPS, "cuda", amp, args.backbone)
            row = {"setting": s.name, "input": f"{s.height}x{s.width}", "bev_resolution_m": s.bev_resolution,
                   "backbone": args.backbone, "device": "cuda", "threads": None,
                   "precision": "float16 autocast + GradScaler" if amp else "float32", **r}
            train.append(row)
            print(f"[train, cuda, {row['precision']}, {s.label}] {r['s_iter']:.4f} s/iter (median of {r['steps']} "
                  f"after {CUDA_WARMUP_STEPS} warm-up), peak allocated {r['peak_mib']:.0f} MiB", flush=True)
            torch.cuda.empty_cache()
    return infer, train


def markdown(results: dict) -> str:
    """Return the figures of `results` as markdown tables."""
    def mib(v):
        return "-" if v is None else f"{v:.1f}"

    lines = ["| input, grid | backbone | depth head | device | threads | FPS | s / frame | peak memory MiB | "
             "activations MiB | pixel Gaussians |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results["inference"]:
        where = f"{r['input']}, {r['bev_resolution_m']:.1f} m ({r['bev_size']}x{r['bev_size']})"
        lines.append(f"| {where} | {r['backbone']} | {r['depth_head']} | {r['device']} | {r['threads'] or '-'} | "
                     f"{r['fps']:.3f} | {r['s_frame']:.4f} ({r['runs']}) | {mib(r['memory_mib'])} | "
                     f"{mib(r.get('activations_mib'))} | {r['pixel_gaussians']} |")
    lines += ["", "| training, input, grid | device | threads / precision | s / iter | timed steps | peak memory MiB |",
              "|---|---|---|---|---|---|"]
    for r in results["train"]:
        how = r.get("precision") if r["device"] == "cuda" else f"{r['threads']} thread(s), float32"
        lines.append(f"| {r['input']}, {r['bev_resolution_m']:.1f} m | {r['device']} | {how} | {r['s_iter']:.4f} | "
                     f"{r['steps']} | {mib(r.get('peak_mib'))} |")
    lines += ["", "| student backbone | parameters | of which backbone | MiB float32 |", "|---|---|---|---|"]
    for r in results["parameters"]:
        lines.append(f"| {r['backbone']} | {r['parameters']:,} | {r['backbone_parameters']:,} | {r['mib_float32']:.2f} |")
    sp = results["splat_vs_dense"]
    lines += ["", f"BEV splat fwd + bwd ({sp['input']} input, {sp['bev_size']}x{sp['bev_size']} grid, uniform depth, "
                  f"backend {sp['backend']}): {sp['fast_s']:.3f} s vs dense reference {sp['dense_s']:.3f} s, "
                  f"{sp['ratio']:.1f}x ({sp['pairs']:.2e} Gaussian-cell pairs)."]
    if not results["cuda"]["available"]:
        lines.append("CUDA: skipped (no GPU visible to torch).")
    elif "error" in results["cuda"]:
        lines.append(f"CUDA ({results['cuda']['device']}): failed: {results['cuda']['error']}")
    env = results["environment"]
    lines.append(f"CPU: {env['cpus']} core(s) visible, load average {env['load_start']:.2f} at start, "
                 f"{env['load_end']:.2f} at end; torch {env['torch']}, splat backend {env['splat_backend_cpu']}.")
    return "\n".join(lines)


def main() -> None:
    from cli.distill import DEFAULT_BEV_RESOLUTION, DEFAULT_IMAGE_SIZE

    from ovrecon.distill.student import BACKBONES, StudentConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--image-size", default="224x480", help="The paper setting's input HEIGHTxWIDTH (0.5 m grid).")
    ap.add_argument("--train-size", default=DEFAULT_IMAGE_SIZE,
                    help=f"The CPU setting's input HEIGHTxWIDTH ({DEFAULT_BEV_RESOLUTION} m grid), also used for training.")
    ap.add_argument("--repeats", type=int, default=3, help="Timed forward passes per figure (median).")
    ap.add_argument("--threads", default="1,2", help="Comma-separated torch thread counts for the CPU figures.")
    ap.add_argument("--backbone", default=StudentConfig().backbone, choices=BACKBONES)
    ap.add_argument("--skip-uniform", action="store_true", help="Skip the uniform depth head (the slow worst case).")
    ap.add_argument("--train-steps", type=int, default=3, help="Timed CPU training steps (after one warm-up).")
    ap.add_argument("--cuda-steps", type=int, default=20, help="Timed CUDA training steps per precision.")
    ap.add_argument("--json", type=Path, help="Also write every figure to this JSON file.")
    args = ap.parse_args()
    import torch

    threads = [int(v) for v in args.threads.split(",")]
    if args.repeats < 1 or args.train_steps < 1 or args.cuda_steps < 1 or min(threads) < 1:
        ap.error("--repeats, --train-steps, --cuda-steps and --threads must be >= 1")
    settings = [Setting("paper", *parse_size(args.image_size), 0.5),
                Setting("cpu", *parse_size(args.train_size), float(DEFAULT_BEV_RESOLUTION))]
    depths = [d for d in DEPTH_HEADS if not (args.skip_uniform and d == "uniform")]
    env = {"torch": torch.__version__, "cpus": len(os.sched_getaffinity(0)), "default_threads": torch.get_num_threads(),
           "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"), "load_start": os.getloadavg()[0],
           "splat_backend_cpu": splat_backend("cpu"), "cuda": torch.cuda.is_available()}
    print(f"torch {env['torch']}, {env['cpus']} CPU core(s) visible, default threads {env['default_threads']}, "
          f"OMP_NUM_THREADS={env['OMP_NUM_THREADS']}, load average {env['load_start']:.2f}, "
          f"CPU splat backend {env['splat_backend_cpu']}", flush=True)
    if max(threads) > env["cpus"]:
        print(f"note: {max(threads)} threads on {env['cpus']} visible core(s): oversubscribed")

    results = {"environment": env, "settings": [vars(s) for s in settings],
               "parameters": [parameter_counts(b) for b in BACKBONES]}
    for r in results["parameters"]:
        print(f"[params, {r['backbone']}] {r['parameters']} ({r['mib_float32']:.2f} MiB float32; backbone "
              f"{r['backbone_parameters']})")
    results["inference"] = cpu_inference(settings, depths, threads, args)

    torch.set_num_threads(1)
    small = Setting("splat", 64, 128, 1.0)
    st = make_student(small, "uniform", backbone=args.backbone)
    _, cams = rig(small.width, small.height)
    fast, dense, pairs = splat_vs_dense(st, torch.rand(6, 3, small.height, small.width), cams)
    results["splat_vs_dense"] = {"input": "64x128", "bev_size": st.config.bev_size, "backend": splat_backend("cpu"),
                                 "threads": 1, "fast_s": fast, "dense_s": dense, "ratio": dense / fast, "pairs": pairs}
    print(f"[splat fwd+bwd, 64x128 input, 100x100 grid, uniform depth, 1 thread] fast {fast:.3f} s, dense reference "
          f"{dense:.3f} s: {dense / fast:.1f}x ({pairs:.2e} Gaussian-cell pairs)", flush=True)

    cpu = settings[1]
    results["train"] = []
    for n in threads:
        torch.set_num_threads(n)
        r = train_seconds(cpu, args.train_steps, backbone=args.backbone)
        row = {"setting": cpu.name, "input": f"{cpu.height}x{cpu.width}", "bev_resolution_m": cpu.bev_resolution,
               "backbone": args.backbone, "device": "cpu", "threads": torch.get_num_threads(), "precision": "float32", **r}
        results["train"].append(row)
        print(f"[train, cpu, {row['threads']} thread(s), {cpu.label}, init depth] {r['s_iter']:.3f} s/iter "
              f"(median of {r['steps']} after 1 warm-up)", flush=True)

    results["cuda"] = {"available": torch.cuda.is_available()}
    if torch.cuda.is_available():
        results["cuda"].update(device=torch.cuda.get_device_name(0), splat_backend=splat_backend("cuda"))
        print(f"CUDA: {results['cuda']['device']}, splat backend {results['cuda']['splat_backend']}")
        try:
            infer, train = cuda_figures(settings, depths, args)
        except Exception as exc:  # keep the CPU figures: report, write them, then fail
            traceback.print_exc()
            results["cuda"]["error"] = f"{type(exc).__name__}: {exc}"
        else:
            results["inference"] += infer
            results["train"] += train
    else:
        print("CUDA: skipped (no GPU visible to torch)")

    env["load_end"] = os.getloadavg()[0]
    print("\n" + markdown(results))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
        print(f"\nwrote {args.json}")
    if "error" in results["cuda"]:
        sys.exit(f"CUDA figures failed: {results['cuda']['error']}")


if __name__ == "__main__":
    main()
