"""Closed-form Gaussian quantities of BAGD: KL divergences and the symmetric BAGD term.

Convention:
    A 3D Gaussian is (mean [..., 3], covariance [..., 3, 3]) in the ego frame (metres). The
    BAGD term of a student Gaussian G_hat and a teacher Gaussian G* over the supervised BEV
    cells V is ``1 / (2 |V|) sum_V [KL(G_hat || G*) + KL(G* || G_hat)]`` with, in k dimensions,
    ``KL(0 || 1) = 1/2 [tr(S1^-1 S0) + (mu1 - mu0)^T S1^-1 (mu1 - mu0) - k + ln(det S1 / det S0)]``.
    Both covariances get ``floor * I`` added first (`COV_FLOOR`), the same floor the student's
    lifting adds: a teacher splat flattened to a millimetre would otherwise make the term
    unbounded and let it swamp the segmentation loss at any weight.
"""

from __future__ import annotations

from ovrecon.errors import InvalidValueError, ShapeError

COV_FLOOR = 0.01  # m^2: (10 cm)^2 added to both covariances before the KL


def _check_pair(mu0, S0, mu1, S1) -> int:
    k = mu0.shape[-1]
    for name, t, shape in (("mu0", mu0, mu0.shape[:-1] + (k,)), ("mu1", mu1, mu0.shape[:-1] + (k,)),
                           ("S0", S0, mu0.shape[:-1] + (k, k)), ("S1", S1, mu0.shape[:-1] + (k, k))):
        if tuple(t.shape) != tuple(shape):
            raise ShapeError(f"{name}: expected shape {tuple(shape)}, got {tuple(t.shape)}")
    return k


def gaussian_kl(mu0, S0, mu1, S1):
    """Return KL(N(mu0, S0) || N(mu1, S1)) [...] in closed form (natural log), through Cholesky factors.

    Args:
        mu0, mu1: [..., k] means; S0, S1: [..., k, k] symmetric positive-definite covariances.
    """
    import torch

    k = _check_pair(mu0, S0, mu1, S1)
    L1 = torch.linalg.cholesky(S1)
    L0 = torch.linalg.cholesky(S0)
    # tr(S1^-1 S0) = ||L1^-1 L0||_F^2; the Mahalanobis term = ||L1^-1 (mu1 - mu0)||^2.
    M = torch.linalg.solve_triangular(L1, L0, upper=False)
    diff = (mu1 - mu0).unsqueeze(-1)
    z = torch.linalg.solve_triangular(L1, diff, upper=False)
    trace = (M * M).sum(dim=(-2, -1))
    maha = (z * z).sum(dim=(-2, -1))
    logdet1 = 2.0 * torch.log(torch.diagonal(L1, dim1=-2, dim2=-1)).sum(-1)
    logdet0 = 2.0 * torch.log(torch.diagonal(L0, dim1=-2, dim2=-1)).sum(-1)
    return 0.5 * (trace + maha - k + logdet1 - logdet0)


def symmetric_kl(mu0, S0, mu1, S1):
    """Return 1/2 [KL(0 || 1) + KL(1 || 0)] [...] of two sets of Gaussians (shapes as `gaussian_kl`)."""
    return 0.5 * (gaussian_kl(mu0, S0, mu1, S1) + gaussian_kl(mu1, S1, mu0, S0))


BAGD_NORMS = ("log1p", "none")


def bagd_term(student_means, student_covs, teacher_means, teacher_covs, mask, floor: float = COV_FLOOR,
              normalise: str = "none"):
    """Return the BAGD loss (a scalar): the symmetric KL averaged over the cells where `mask` is set.

    Args:
        student_means: [..., 3]; student_covs: [..., 3, 3] (the student's BEV Gaussian per cell).
        teacher_means: [..., 3]; teacher_covs: [..., 3, 3] (the teacher's top-1 Gaussian per cell).
        mask: [...] bool, the supervised cells V. No cell gives 0 (with a graph, so backward works).
        floor: added to both covariances' diagonals (m^2), see the module's Convention.
        normalise: "none" (the paper's mean of the symmetric KL) or "log1p" (the mean of
            log(1 + KL) per Gaussian pair: the same minimum, but a pair whose KL is in the
            thousands, a student pixel Gaussian stretched along its ray, weighs ~7 instead of
            ~1e3, so one weight suits the term from the first step to the last).
    """
    import torch

    if tuple(mask.shape) != tuple(student_means.shape[:-1]):
        raise ShapeError(f"mask: expected shape {tuple(student_means.shape[:-1])}, got {tuple(mask.shape)}")
    if not bool(mask.any()):
        return student_means.sum() * 0.0
    eye = torch.eye(3, dtype=student_covs.dtype, device=student_covs.device) * floor
    s_mu, s_S = student_means[mask], student_covs[mask] + eye
    t_mu, t_S = teacher_means[mask].to(s_mu.dtype), teacher_covs[mask].to(s_S.dtype) + eye
    if normalise not in BAGD_NORMS:
        raise InvalidValueError(f"normalise: expected one of {BAGD_NORMS}, got {normalise!r}")
    kl = symmetric_kl(s_mu, s_S, t_mu, t_S)
    return (torch.log1p(kl) if normalise == "log1p" else kl).mean()
