"""Tile-binned, depth-sorted front-to-back alpha compositing with a hand-written backward pass.

Convention:
    3DGS's compositing rules, applied per pixel to its Gaussians sorted by depth (front first):
    ``alpha_k = min(0.99, o_k G_k(pixel))``; a Gaussian with ``alpha_k < 1/255`` (or a
    non-negative exponent) is skipped; ``T_k = prod_{j<k} (1 - alpha_j)``; the pixel stops at
    the first Gaussian whose ``T_k (1 - alpha_k) < 1e-4`` (that one is left out, as 3DGS does).
    Outputs are ``sum_k w_k f_k`` (features), ``sum_k w_k d_k`` (depth) and ``sum_k w_k``
    (= 1 - prod (1 - alpha_k), the accumulated alpha) with ``w_k = alpha_k T_k``, and the top-1
    contributor ``argmax_k w_k`` (lowest depth rank on ties), without any background.

How it is fast on CPU: each splat is binned into the 16x16 tiles its 1/255 ellipse box touches;
(tile, depth-rank) pairs are sorted once; tiles are processed in chunks whose per-tile lists are
padded to the longest in the chunk (tiles are grouped by list length so padding stays small),
giving dense [tiles, 256 pixels, K] tensors that vectorise. The backward pass recomputes each
chunk instead of keeping activations, so memory stays bounded by ``chunk_elements``.
"""

from __future__ import annotations

from dataclasses import dataclass

T_MIN = 1e-4
ALPHA_MAX = 0.99
ALPHA_MIN = 1.0 / 255.0


@dataclass(frozen=True, eq=False)
class TileBins:
    """Splats binned to tiles: sorted splat ids, per-tile start/count, and the processing chunks."""

    splats: "object"  # [P] long, splat index of each (tile, splat) pair, sorted by (tile, depth)
    starts: "object"  # [V * tiles] long
    counts: "object"  # [V * tiles] long (after the optional cap)
    chunks: tuple  # of [Tc] long tensors of tile ids, each chunk padded to its own K
    tiles_x: int
    tiles_y: int
    tile_size: int
    truncated: int  # pairs dropped by max_per_tile
    extents: "object" = None  # [M, 2] the splats' 1/255 box half-sides (the compiled path culls rows with them)


def bin_splats(means2d, extents, depths, view_ids, num_views: int, width: int, height: int,
               tile_size: int = 16, max_per_tile: int | None = None, chunk_elements: int = 1 << 21,
               chunked: bool = True) -> TileBins:
    """Return the `TileBins` of M splats (means2d [M, 2], extents [M, 2], depths [M], view_ids [M]).

    ``chunked=False`` leaves `chunks` empty (the compiled compositor walks the per-tile lists itself).
    """
    import numpy as np
    import torch

    device = means2d.device
    tiles_x = (width + tile_size - 1) // tile_size
    tiles_y = (height + tile_size - 1) // tile_size
    n_tiles = tiles_x * tiles_y
    m = means2d.detach()
    M = m.shape[0]
    if M == 0:
        empty = torch.zeros(0, dtype=torch.long, device=device)
        zeros = torch.zeros(num_views * n_tiles, dtype=torch.long, device=device)
        return TileBins(empty, zeros, zeros, (), tiles_x, tiles_y, tile_size, 0, extents)
    lo = torch.floor((m - extents) / tile_size).long()
    hi = torch.floor((m + extents) / tile_size).long()
    tx0, tx1 = lo[:, 0].clamp(0, tiles_x - 1), hi[:, 0].clamp(0, tiles_x - 1)
    ty0, ty1 = lo[:, 1].clamp(0, tiles_y - 1), hi[:, 1].clamp(0, tiles_y - 1)
    nx, ny = tx1 - tx0 + 1, ty1 - ty0 + 1
    per_splat = nx * ny
    total = int(per_splat.sum())
    splat = torch.repeat_interleave(torch.arange(M, device=device), per_splat)
    first = torch.cumsum(per_splat, 0) - per_splat
    local = torch.arange(total, device=device) - first[splat]
    tx = tx0[splat] + local % nx[splat]
    ty = ty0[splat] + torch.div(local, nx[splat], rounding_mode="floor")
    tile = view_ids[splat] * n_tiles + ty * tiles_x + tx
    rank = torch.empty(M, dtype=torch.long, device=device)
    rank[torch.argsort(depths.detach(), stable=True)] = torch.arange(M, device=device)
    order = torch.argsort(tile * M + rank[splat])
    splat, tile = splat[order], tile[order]
    counts = torch.bincount(tile, minlength=num_views * n_tiles)
    starts = torch.cumsum(counts, 0) - counts
    truncated = 0
    if max_per_tile is not None and int(counts.max()) > max_per_tile:
        truncated = int((counts - max_per_tile).clamp(min=0).sum())
        counts = counts.clamp(max=max_per_tile)
    if not chunked:
        return TileBins(splat, starts, counts, (), tiles_x, tiles_y, tile_size, truncated, extents)
    # Chunks: non-empty tiles by increasing list length, cut so tiles x 256 x K <= chunk_elements.
    counts_np = counts.cpu().numpy()
    nonempty = np.nonzero(counts_np)[0]
    nonempty = nonempty[np.argsort(counts_np[nonempty], kind="stable")]
    pixels = tile_size * tile_size
    chunks, begin = [], 0
    sorted_counts = counts_np[nonempty]
    while begin < len(nonempty):
        # the largest end with (end - begin) * K(end - 1) * pixels <= budget (at least one tile)
        span = np.arange(1, len(nonempty) - begin + 1)
        cost = span * sorted_counts[begin:] * pixels
        take = max(1, int(np.searchsorted(cost, chunk_elements, side="right")))
        chunks.append(torch.as_tensor(nonempty[begin:begin + take], device=device))
        begin += take
    return TileBins(splat, starts, counts, tuple(chunks), tiles_x, tiles_y, tile_size, truncated, extents)


def _chunk_geometry(bins: TileBins, tiles, width: int, height: int):
    """Return splat ids [Tc, K], pad mask [Tc, K], pixel centres [Tc, P, 2], flat pixel ids [Tc, P], pixel mask."""
    import torch

    device = tiles.device
    ts = bins.tile_size
    n_tiles = bins.tiles_x * bins.tiles_y
    counts = bins.counts[tiles]
    K = int(counts.max())
    slot = torch.arange(K, device=device)
    pad_ok = slot[None, :] < counts[:, None]
    pos = (bins.starts[tiles][:, None] + slot[None, :]).clamp(max=max(bins.splats.numel() - 1, 0))
    ids = torch.where(pad_ok, bins.splats[pos], torch.zeros_like(pos))
    view = torch.div(tiles, n_tiles, rounding_mode="floor")
    within = tiles - view * n_tiles
    ty = torch.div(within, bins.tiles_x, rounding_mode="floor")
    tx = within - ty * bins.tiles_x
    local = torch.arange(ts * ts, device=device)
    px = tx[:, None] * ts + local[None, :] % ts
    py = ty[:, None] * ts + torch.div(local[None, :], ts, rounding_mode="floor")
    pix_ok = (px < width) & (py < height)
    flat = view[:, None] * (height * width) + py * width + px
    flat = torch.where(pix_ok, flat, torch.zeros_like(flat))
    return ids, pad_ok, px, py, flat, pix_ok


def _chunk_forward(means2d, conics, opacities, ids, pad_ok, px, py):
    """Return the per-(pixel, splat) quantities [Tc, P, K] of one chunk (no autograd)."""
    import torch

    dtype = means2d.dtype
    mx, my = means2d[ids, 0], means2d[ids, 1]
    A, B, C = conics[ids, 0], conics[ids, 1], conics[ids, 2]
    dx = (px.to(dtype) + 0.5)[:, :, None] - mx[:, None, :]
    dy = (py.to(dtype) + 0.5)[:, :, None] - my[:, None, :]
    power = -0.5 * (A[:, None, :] * dx * dx + C[:, None, :] * dy * dy) - B[:, None, :] * dx * dy
    G = torch.exp(power)
    raw = opacities[ids][:, None, :] * G
    use = pad_ok[:, None, :] & (power <= 0) & (raw >= ALPHA_MIN)
    alpha = torch.where(use, raw.clamp(max=ALPHA_MAX), torch.zeros_like(raw))
    one_minus = 1.0 - alpha
    T_after = torch.cumprod(one_minus, dim=-1)
    T = torch.cat([torch.ones_like(T_after[..., :1]), T_after[..., :-1]], dim=-1)
    included = T_after >= T_MIN
    w = torch.where(included, alpha * T, torch.zeros_like(alpha))
    return dict(dx=dx, dy=dy, A=A, B=B, C=C, G=G, raw=raw, use=use, alpha=alpha, one_minus=one_minus,
                T=T, included=included, w=w)


def _composite_forward(means2d, conics, opacities, depths, features, bins: TileBins, num_views, width, height):
    import torch

    D = features.shape[1]
    dtype, device = features.dtype, features.device
    n_pix = num_views * height * width
    out_f = torch.zeros(n_pix, D, dtype=dtype, device=device)
    out_d = torch.zeros(n_pix, dtype=dtype, device=device)
    out_a = torch.zeros(n_pix, dtype=dtype, device=device)
    top_id = torch.full((n_pix,), -1, dtype=torch.long, device=device)
    top_w = torch.zeros(n_pix, dtype=dtype, device=device)
    for tiles in bins.chunks:
        ids, pad_ok, px, py, flat, pix_ok = _chunk_geometry(bins, tiles, width, height)
        q = _chunk_forward(means2d, conics, opacities, ids, pad_ok, px, py)
        w = q["w"]
        f = torch.bmm(w, features[ids])  # [Tc, P, D]
        d = (w * depths[ids][:, None, :]).sum(-1)
        a = w.sum(-1)
        best_w, best_k = w.max(dim=-1)
        best_id = torch.where(best_w > 0, torch.gather(ids, 1, best_k), torch.full_like(best_k, -1))
        sel = flat[pix_ok]
        out_f[sel] = f[pix_ok]
        out_d[sel] = d[pix_ok]
        out_a[sel] = a[pix_ok]
        top_id[sel] = best_id[pix_ok]
        top_w[sel] = best_w[pix_ok]
    shape = (num_views, height, width)
    return out_f.reshape(*shape, D), out_d.reshape(shape), out_a.reshape(shape), top_id.reshape(shape), top_w.reshape(shape)


def _composite_backward(means2d, conics, opacities, depths, features, bins, num_views, width, height, g_f, g_d, g_a):
    import torch

    D = features.shape[1]
    g_f = g_f.reshape(-1, D)
    g_d = g_d.reshape(-1)
    g_a = g_a.reshape(-1)
    grad_means = torch.zeros_like(means2d)
    grad_conics = torch.zeros_like(conics)
    grad_op = torch.zeros_like(opacities)
    grad_depth = torch.zeros_like(depths)
    grad_feat = torch.zeros_like(features)
    for tiles in bins.chunks:
        ids, pad_ok, px, py, flat, pix_ok = _chunk_geometry(bins, tiles, width, height)
        q = _chunk_forward(means2d, conics, opacities, ids, pad_ok, px, py)
        w, T, one_minus = q["w"], q["T"], q["one_minus"]
        okf = pix_ok.to(w.dtype)
        gf = g_f[flat] * okf[..., None]  # [Tc, P, D]
        gd = g_d[flat] * okf
        ga = g_a[flat] * okf
        feat = features[ids]  # [Tc, K, D]
        dep = depths[ids]  # [Tc, K]
        # dL/dw_k for each (pixel, splat): v = g_f . f_k + g_d d_k + g_a
        v = torch.bmm(gf, feat.transpose(1, 2)) + gd[:, :, None] * dep[:, None, :] + ga[:, :, None]
        wv = w * v
        suffix = wv.sum(-1, keepdim=True) - torch.cumsum(wv, dim=-1)  # sum_{j>k} w_j v_j
        d_alpha = T * v - suffix / one_minus
        live = q["included"] & q["use"] & (q["raw"] <= ALPHA_MAX)
        d_alpha = torch.where(live, d_alpha, torch.zeros_like(d_alpha))
        flat_ids = ids.reshape(-1)
        grad_feat.index_add_(0, flat_ids, torch.bmm(w.transpose(1, 2), gf).reshape(-1, D))
        grad_depth.index_add_(0, flat_ids, (w * gd[:, :, None]).sum(1).reshape(-1))
        grad_op.index_add_(0, flat_ids, (d_alpha * q["G"]).sum(1).reshape(-1))
        d_power = d_alpha * q["raw"]
        dx, dy = q["dx"], q["dy"]
        gA = (d_power * dx * dx).sum(1) * -0.5
        gC = (d_power * dy * dy).sum(1) * -0.5
        gB = -(d_power * dx * dy).sum(1)
        A, B, C = q["A"][:, None, :], q["B"][:, None, :], q["C"][:, None, :]
        gmx = (d_power * (A * dx + B * dy)).sum(1)
        gmy = (d_power * (B * dx + C * dy)).sum(1)
        grad_conics.index_add_(0, flat_ids, torch.stack([gA, gB, gC], -1).reshape(-1, 3))
        grad_means.index_add_(0, flat_ids, torch.stack([gmx, gmy], -1).reshape(-1, 2))
    return grad_means, grad_conics, grad_op, grad_depth, grad_feat


def _make_function():
    import torch

    class TileComposite(torch.autograd.Function):
        """Differentiable compositing of binned splats; outputs features, depth, alpha, top-1 id/weight."""

        @staticmethod
        def forward(ctx, means2d, conics, opacities, depths, features, bins, num_views, width, height):
            with torch.no_grad():
                f, d, a, top_id, top_w = _composite_forward(
                    means2d, conics, opacities, depths, features, bins, num_views, width, height
                )
            ctx.save_for_backward(means2d, conics, opacities, depths, features)
            ctx.meta = (bins, num_views, width, height)
            ctx.mark_non_differentiable(top_id, top_w)
            return f, d, a, top_id, top_w

        @staticmethod
        def backward(ctx, g_f, g_d, g_a, _g_id, _g_w):
            means2d, conics, opacities, depths, features = ctx.saved_tensors
            bins, num_views, width, height = ctx.meta
            zeros = lambda g, like: torch.zeros_like(like) if g is None else g  # noqa: E731
            shape = (num_views, height, width)
            g_f = zeros(g_f, torch.empty(*shape, features.shape[1], dtype=features.dtype, device=features.device))
            g_d = zeros(g_d, torch.empty(shape, dtype=depths.dtype, device=depths.device))
            g_a = zeros(g_a, torch.empty(shape, dtype=depths.dtype, device=depths.device))
            with torch.no_grad():
                grads = _composite_backward(
                    means2d, conics, opacities, depths, features, bins, num_views, width, height,
                    g_f.contiguous(), g_d.contiguous(), g_a.contiguous(),
                )
            return (*grads, None, None, None, None)

    return TileComposite


_FUNCTION = None


def composite(means2d, conics, opacities, depths, features, bins: TileBins, num_views: int, width: int, height: int):
    """Return (features [V,H,W,D], depth [V,H,W], alpha [V,H,W], top-1 splat [V,H,W], top-1 weight [V,H,W])."""
    global _FUNCTION
    if _FUNCTION is None:
        _FUNCTION = _make_function()
    return _FUNCTION.apply(means2d, conics, opacities, depths, features, bins, num_views, width, height)
