"""Small synthetic scenes for the splat tests: a forward camera and random Gaussians in front of it."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.geometry import Camera, RigidTransform  # noqa: E402

# Camera frame (x right, y down, z forward) in ego axes (x forward, y left, z up).
R_EGO_CAM_FRONT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def front_camera(width: int = 48, height: int = 40, f: float = 40.0, name: str = "CAM_FRONT") -> Camera:
    """Return a pinhole camera at the ego origin looking along +x."""
    K = np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])
    return Camera(name, K, width, height, RigidTransform.from_rt(R_EGO_CAM_FRONT, np.zeros(3), "ego", f"cam:{name}"))


def random_gaussians(n: int, seed: int = 0, dtype=None, depth=(2.0, 10.0), spread=(6.0, 4.0), log_scale=(-2.5, -1.0), dim: int = 3):
    """Return (means, quats, log_scales, opacity_logits, features) of n Gaussians in front of `front_camera`."""
    dtype = dtype or torch.float64
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.rand(*s, generator=g, dtype=dtype)  # noqa: E731
    means = torch.stack(
        [depth[0] + r(n) * (depth[1] - depth[0]), (r(n) - 0.5) * spread[0], (r(n) - 0.5) * spread[1]], -1
    )
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    log_scales = log_scale[0] + r(n, 3) * (log_scale[1] - log_scale[0])
    opacity_logits = torch.randn(n, generator=g, dtype=dtype)
    features = r(n, dim)
    return means, quats, log_scales, opacity_logits, features


@pytest.fixture
def camera():
    return front_camera()
