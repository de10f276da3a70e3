// Tile compositing of binned 2D Gaussians on CPU: forward front to back with early termination,
// backward back to front from the saved final transmittance (3DGS); float32 and float64.
//
// The rules are those of ovrecon/splat/composite.py (its Convention block); the inputs are its
// TileBins: `splats` holds the splat of every (tile, splat) pair sorted by (tile, depth) and
// `starts`/`counts` index them per tile (tile = view * tiles_y * tiles_x + ty * tiles_x + tx).
//
// Layout of the work: OpenMP over tiles (dynamic, longest lists first); inside a tile the loop
// runs over its splats in depth order and, for each, over the rows of the tile that its 1/255
// box covers, vectorised across the pixels of a row (and across them again for each feature
// channel). Per-pixel state (transmittance, done flag, accumulators) lives in small per-thread
// arrays; a tile stops once all its pixels have terminated. Pixels outside a splat's box get
// alpha < 1/255 by construction of the box (ovrecon/splat/projection.py), so skipping them is
// exact. The backward writes one gradient row per (tile, splat) pair (no races, deterministic);
// Python reduces the rows to splats.
//
// A plain C ABI (ctypes), so the build needs only a C++ compiler and no torch or Python headers.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

namespace {

constexpr double kTMin = 1e-4;
constexpr double kAlphaMax = 0.99;
constexpr double kAlphaMin = 1.0 / 255.0;

// exp for float on [-6, 0]; arguments outside are clamped to it (below -6 no Gaussian reaches alpha
// 1/255, above 0 the pixel is skipped, so callers never use those values, and they stay finite):
// 2^n * p(r) with n = round(x / ln 2), |r| <= ln2 / 2, a degree-6 polynomial; about 1 ulp, vectorises.
inline float exp_clamped(float x) {
  x = x < -6.0f ? -6.0f : (x > 0.0f ? 0.0f : x);
  const int32_t ni = static_cast<int32_t>(x * 1.44269504088896341f - 0.5f);  // round to nearest for x <= 0
  const float n = static_cast<float>(ni);
  const float r = (x - n * 0.693359375f) + n * 2.12194440e-4f;
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * r * r + r + 1.0f;
  const int32_t bits = (ni + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

inline double exp_clamped(double x) { return std::exp(x); }

struct Tiling {
  int64_t num_views, width, height, tile_size, tiles_x, tiles_y;
};

// Non-empty tiles, longest list first (long tiles start early, so the parallel tail stays short).
std::vector<int64_t> tile_order(const int64_t* counts, int64_t n_tiles) {
  std::vector<int64_t> order;
  for (int64_t t = 0; t < n_tiles; ++t)
    if (counts[t] > 0) order.push_back(t);
  std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return counts[a] > counts[b]; });
  return order;
}

struct TileGeom {
  int64_t view, x0, y0, w, h;  // first pixel, size clipped to the image
};

TileGeom tile_geom(const Tiling& L, int64_t tile) {
  const int64_t per_view = L.tiles_x * L.tiles_y;
  const int64_t view = tile / per_view, within = tile % per_view;
  const int64_t x0 = (within % L.tiles_x) * L.tile_size, y0 = (within / L.tiles_x) * L.tile_size;
  return {view, x0, y0, std::min(L.tile_size, L.width - x0), std::min(L.tile_size, L.height - y0)};
}

// Rows [r0, r1) of the tile that the box mean +- extent can reach (pixel centres at +0.5), widened
// by one row each way (the exact alpha test follows); false when the box misses the tile.
inline int64_t floor_to_index(double x) {  // floor, clamped so that huge boxes stay representable
  return static_cast<int64_t>(std::floor(std::min(std::max(x, -1e15), 1e15)));
}

template <typename scalar_t>
bool rows_in_tile(const TileGeom& t, scalar_t mx, scalar_t my, scalar_t ex, scalar_t ey, int64_t& r0, int64_t& r1) {
  const double x = mx, y = my, hx = ex, hy = ey;
  const int64_t c0 = std::max<int64_t>(0, floor_to_index(x - hx - 0.5) - t.x0 - 1);
  const int64_t c1 = std::min<int64_t>(t.w, floor_to_index(x + hx - 0.5) - t.x0 + 2);
  r0 = std::max<int64_t>(0, floor_to_index(y - hy - 0.5) - t.y0 - 1);
  r1 = std::min<int64_t>(t.h, floor_to_index(y + hy - 0.5) - t.y0 + 2);
  return c0 < c1 && r0 < r1;
}

// Pixel centres of the tile's lanes (p = row * S + col); lanes outside the image are flagged.
template <typename scalar_t>
void tile_lanes(const TileGeom& t, int64_t S, scalar_t* U, scalar_t* V, int32_t* outside) {
  for (int64_t r = 0; r < S; ++r) {
    for (int64_t c = 0; c < S; ++c) {
      U[r * S + c] = static_cast<scalar_t>(t.x0 + c) + static_cast<scalar_t>(0.5);
      V[r * S + c] = static_cast<scalar_t>(t.y0 + r) + static_cast<scalar_t>(0.5);
      outside[r * S + c] = (c >= t.w || r >= t.h) ? 1 : 0;
    }
  }
}

// CT > 0: channel count known at compile time (unrolled inside the pixel loop); CT == 0: `dim`.
template <typename scalar_t, int CT>
void forward(const scalar_t* means, const scalar_t* conics, const scalar_t* opac, const scalar_t* depths,
             const scalar_t* feats, const scalar_t* extents, int64_t dim, const int64_t* splats, const int64_t* starts,
             const int64_t* counts, Tiling L, int nthreads, scalar_t* out_f, scalar_t* out_d, scalar_t* out_a,
             int64_t* top_id, scalar_t* top_w, scalar_t* final_T, int32_t* last) {
  const int64_t C = CT > 0 ? CT : dim;
  const int64_t n_tiles = L.num_views * L.tiles_x * L.tiles_y;
  const std::vector<int64_t> order = tile_order(counts, n_tiles);
  const int64_t n_order = static_cast<int64_t>(order.size());
  const int64_t S = L.tile_size, NP = S * S;
  const scalar_t amin = static_cast<scalar_t>(kAlphaMin), amax = static_cast<scalar_t>(kAlphaMax);
  const scalar_t tmin = static_cast<scalar_t>(kTMin);
#pragma omp parallel num_threads(nthreads)
  {
    // Per-lane flags and list positions are kept as scalar_t too (exact below 2^24), so that every
    // select in the pixel loop has one lane type and the loop vectorises.
    std::vector<scalar_t> U(NP), V(NP), T(NP), acc_d(NP), best_w(NP), acc_f(NP * C), wbuf(NP), best(NP),
        stop_at(NP), done(NP);
    std::vector<int32_t> outside(NP);
#pragma omp for schedule(dynamic, 1)
    for (int64_t oi = 0; oi < n_order; ++oi) {
      const int64_t tile = order[oi];
      const TileGeom t = tile_geom(L, tile);
      const int64_t count = counts[tile];
      const int64_t* ids = splats + starts[tile];
      tile_lanes(t, S, U.data(), V.data(), outside.data());
      for (int64_t p = 0; p < NP; ++p) done[p] = outside[p] ? scalar_t(1) : scalar_t(0);  // and stay done
      std::fill(T.begin(), T.end(), scalar_t(1));
      std::fill(acc_d.begin(), acc_d.end(), scalar_t(0));
      std::fill(best_w.begin(), best_w.end(), scalar_t(0));
      std::fill(acc_f.begin(), acc_f.end(), scalar_t(0));
      std::fill(best.begin(), best.end(), scalar_t(-1));
      std::fill(stop_at.begin(), stop_at.end(), static_cast<scalar_t>(count));
      int64_t alive = t.w * t.h;
      scalar_t* Tp = T.data();
      scalar_t* dp = acc_d.data();
      scalar_t* bw = best_w.data();
      scalar_t* af = acc_f.data();
      scalar_t* wb = wbuf.data();
      scalar_t* bi = best.data();
      scalar_t* dn = done.data();
      scalar_t* sa = stop_at.data();
      const scalar_t* Up = U.data();
      const scalar_t* Vp = V.data();
      for (int64_t k = 0; k < count && alive > 0; ++k) {
        const int64_t g = ids[k];
        const scalar_t mx = means[2 * g], my = means[2 * g + 1];
        int64_t r0, r1;
        if (!rows_in_tile(t, mx, my, extents[2 * g], extents[2 * g + 1], r0, r1)) continue;
        const scalar_t A = conics[3 * g], B = conics[3 * g + 1], Cc = conics[3 * g + 2];
        const scalar_t o = opac[g], dep = depths[g];
        const scalar_t* f = feats + g * C;
        const int64_t p0 = r0 * S, p1 = r1 * S;
        const scalar_t kf = static_cast<scalar_t>(k);
        scalar_t stopped = 0;
#pragma omp simd reduction(+ : stopped)
        for (int64_t p = p0; p < p1; ++p) {
          const scalar_t dx = Up[p] - mx, dy = Vp[p] - my;
          const scalar_t power = static_cast<scalar_t>(-0.5) * (A * dx * dx + Cc * dy * dy) - B * dx * dy;
          const scalar_t raw = o * exp_clamped(power);
          // alpha is 0 where the splat does not count, so T_next == T there; few booleans keep it vectorisable
          const scalar_t alpha = ((dn[p] == scalar_t(0)) & (power <= 0) & (raw >= amin)) ? (raw < amax ? raw : amax)
                                                                                         : scalar_t(0);
          const scalar_t T_next = Tp[p] * (1 - alpha);
          // T >= 1e-4 holds before every step (it only takes accepted values), so T_next < 1e-4 implies
          // alpha > 0: this splat stops the pixel and it and all behind it are left out (3DGS)
          const bool stop = T_next < tmin;
          const scalar_t w = stop ? scalar_t(0) : alpha * Tp[p];
          dp[p] += w * dep;
          const bool better = w > bw[p];
          bw[p] = better ? w : bw[p];
          bi[p] = better ? kf : bi[p];
          Tp[p] = stop ? Tp[p] : T_next;
          dn[p] = stop ? scalar_t(1) : dn[p];
          sa[p] = stop ? kf : sa[p];
          stopped += stop ? scalar_t(1) : scalar_t(0);
          if constexpr (CT > 0) {
            for (int ch = 0; ch < CT; ++ch) af[ch * NP + p] += w * f[ch];
          } else {
            wb[p] = w;
          }
        }
        if constexpr (CT == 0) {
          for (int64_t ch = 0; ch < C; ++ch) {
            scalar_t* fr = af + ch * NP;
            const scalar_t fv = f[ch];
#pragma omp simd
            for (int64_t p = p0; p < p1; ++p) fr[p] += wb[p] * fv;
          }
        }
        alive -= static_cast<int64_t>(stopped);
      }
      for (int64_t r = 0; r < t.h; ++r) {
        for (int64_t c = 0; c < t.w; ++c) {
          const int64_t p = r * S + c;
          const int64_t pix = (t.view * L.height + t.y0 + r) * L.width + t.x0 + c;
          for (int64_t ch = 0; ch < C; ++ch) out_f[pix * C + ch] = af[ch * NP + p];
          out_d[pix] = dp[p];
          out_a[pix] = 1 - Tp[p];
          top_id[pix] = bi[p] >= 0 ? ids[static_cast<int64_t>(bi[p])] : -1;
          top_w[pix] = bw[p];
          final_T[pix] = Tp[p];
          last[pix] = static_cast<int32_t>(sa[p]);  // entries [0, last) were walked; the backward revisits exactly those
        }
      }
    }
  }
}

// Gradient row per (tile, splat) pair: [mean x, mean y, A, B, C, opacity, depth, feature 0 .. C-1].
template <typename scalar_t, int CT>
void backward(const scalar_t* means, const scalar_t* conics, const scalar_t* opac, const scalar_t* depths,
              const scalar_t* feats, const scalar_t* extents, int64_t dim, const int64_t* splats, const int64_t* starts,
              const int64_t* counts, Tiling L, int nthreads, const scalar_t* g_f, const scalar_t* g_d,
              const scalar_t* g_a, const scalar_t* final_T, const int32_t* last, scalar_t* pair_grad) {
  const int64_t C = CT > 0 ? CT : dim;
  const int64_t n_tiles = L.num_views * L.tiles_x * L.tiles_y;
  const std::vector<int64_t> order = tile_order(counts, n_tiles);
  const int64_t n_order = static_cast<int64_t>(order.size());
  const int64_t S = L.tile_size, NP = S * S, row = 7 + C;
  const scalar_t amin = static_cast<scalar_t>(kAlphaMin), amax = static_cast<scalar_t>(kAlphaMax);
#pragma omp parallel num_threads(nthreads)
  {
    std::vector<scalar_t> U(NP), V(NP), T(NP), suffix(NP), gd(NP), ga(NP), gf(NP * C), wbuf(NP), val(NP);
    std::vector<int32_t> lastp(NP), outside(NP);
#pragma omp for schedule(dynamic, 1)
    for (int64_t oi = 0; oi < n_order; ++oi) {
      const int64_t tile = order[oi];
      const TileGeom t = tile_geom(L, tile);
      const int64_t start = starts[tile];
      const int64_t* ids = splats + start;
      tile_lanes(t, S, U.data(), V.data(), outside.data());
      std::fill(T.begin(), T.end(), scalar_t(1));
      std::fill(suffix.begin(), suffix.end(), scalar_t(0));
      std::fill(gd.begin(), gd.end(), scalar_t(0));
      std::fill(ga.begin(), ga.end(), scalar_t(0));
      std::fill(gf.begin(), gf.end(), scalar_t(0));
      std::fill(lastp.begin(), lastp.end(), 0);  // lanes off the image walk nothing
      int32_t k_end = 0;
      for (int64_t r = 0; r < t.h; ++r) {
        for (int64_t c = 0; c < t.w; ++c) {
          const int64_t p = r * S + c;
          const int64_t pix = (t.view * L.height + t.y0 + r) * L.width + t.x0 + c;
          T[p] = final_T[pix];
          lastp[p] = last[pix];
          k_end = std::max(k_end, last[pix]);
          gd[p] = g_d[pix];
          ga[p] = g_a[pix];
          for (int64_t ch = 0; ch < C; ++ch) gf[ch * NP + p] = g_f[pix * C + ch];
        }
      }
      scalar_t* Tp = T.data();
      scalar_t* sp = suffix.data();
      scalar_t* wb = wbuf.data();
      scalar_t* vp = val.data();
      const scalar_t* gdp = gd.data();
      const scalar_t* gap = ga.data();
      const scalar_t* gfp = gf.data();
      const int32_t* lp = lastp.data();
      const scalar_t* Up = U.data();
      const scalar_t* Vp = V.data();
      for (int64_t k = k_end - 1; k >= 0; --k) {
        const int64_t g = ids[k];
        const scalar_t mx = means[2 * g], my = means[2 * g + 1];
        int64_t r0, r1;
        if (!rows_in_tile(t, mx, my, extents[2 * g], extents[2 * g + 1], r0, r1)) continue;
        const scalar_t A = conics[3 * g], B = conics[3 * g + 1], Cc = conics[3 * g + 2];
        const scalar_t o = opac[g], dep = depths[g];
        const scalar_t* f = feats + g * C;
        const int64_t p0 = r0 * S, p1 = r1 * S;
        if constexpr (CT == 0) {  // g_f . f_k per pixel, channel by channel
          std::fill(vp + p0, vp + p1, scalar_t(0));
          for (int64_t ch = 0; ch < C; ++ch) {
            const scalar_t* gr = gfp + ch * NP;
            const scalar_t fv = f[ch];
#pragma omp simd
            for (int64_t p = p0; p < p1; ++p) vp[p] += gr[p] * fv;
          }
        }
        scalar_t s_mx = 0, s_my = 0, s_A = 0, s_B = 0, s_C = 0, s_op = 0, s_dep = 0;
#pragma omp simd reduction(+ : s_mx, s_my, s_A, s_B, s_C, s_op, s_dep)
        for (int64_t p = p0; p < p1; ++p) {
          const scalar_t dx = Up[p] - mx, dy = Vp[p] - my;
          const scalar_t power = static_cast<scalar_t>(-0.5) * (A * dx * dx + Cc * dy * dy) - B * dx * dy;
          const scalar_t G = exp_clamped(power);
          const scalar_t raw = o * G;
          const bool ok = (k < lp[p]) & (power <= 0) & (raw >= amin);
          const scalar_t alpha = ok ? (raw < amax ? raw : amax) : scalar_t(0);
          const scalar_t one_minus = 1 - alpha;
          const scalar_t T_before = Tp[p] / one_minus;  // transmittance in front of entry k
          const scalar_t w = alpha * T_before;
          scalar_t dot = 0;
          if constexpr (CT > 0) {
            for (int ch = 0; ch < CT; ++ch) dot += gfp[ch * NP + p] * f[ch];
          } else {
            dot = vp[p];
          }
          const scalar_t v = dot + gdp[p] * dep + gap[p];  // dL/dw_k
          const bool live = ok & (raw <= amax);  // alpha is clamped (no gradient) above 0.99
          const scalar_t d_alpha = live ? T_before * v - sp[p] / one_minus : scalar_t(0);
          const scalar_t d_power = d_alpha * raw;
          s_mx += d_power * (A * dx + B * dy);
          s_my += d_power * (B * dx + Cc * dy);
          s_A += static_cast<scalar_t>(-0.5) * d_power * dx * dx;
          s_B -= d_power * dx * dy;
          s_C += static_cast<scalar_t>(-0.5) * d_power * dy * dy;
          s_op += d_alpha * G;
          s_dep += w * gdp[p];
          sp[p] += w * v;
          Tp[p] = T_before;
          wb[p] = w;
        }
        scalar_t* out = pair_grad + (start + k) * row;
        out[0] = s_mx;
        out[1] = s_my;
        out[2] = s_A;
        out[3] = s_B;
        out[4] = s_C;
        out[5] = s_op;
        out[6] = s_dep;
        for (int64_t ch = 0; ch < C; ++ch) {  // dL/df_k = sum over pixels of w_k g_f
          const scalar_t* gr = gfp + ch * NP;
          scalar_t s = 0;
#pragma omp simd reduction(+ : s)
          for (int64_t p = p0; p < p1; ++p) s += wb[p] * gr[p];
          out[7 + ch] = s;
        }
      }
    }
  }
}

template <typename Fn>
void dispatch_channels(int64_t dim, Fn fn) {
  if (dim == 1) fn(std::integral_constant<int, 1>{});
  else if (dim == 3) fn(std::integral_constant<int, 3>{});
  else if (dim == 4) fn(std::integral_constant<int, 4>{});
  else fn(std::integral_constant<int, 0>{});
}

}  // namespace

#define OVR_EXPORT extern "C" __attribute__((visibility("default")))
#define OVR_ARGS(T)                                                                                             \
  const T *means, const T *conics, const T *opac, const T *depths, const T *feats, const T *extents, int64_t dim, \
      const int64_t *splats, const int64_t *starts, const int64_t *counts, int64_t num_views, int64_t width,     \
      int64_t height, int64_t tile_size, int64_t tiles_x, int64_t tiles_y, int nthreads

OVR_EXPORT int ovr_abi_version() { return 1; }

OVR_EXPORT void ovr_forward_f32(OVR_ARGS(float), float* out_f, float* out_d, float* out_a, int64_t* top_id,
                                float* top_w, float* final_T, int32_t* last) {
  dispatch_channels(dim, [&](auto ct) {
  forward<float, decltype(ct)::value>(means, conics, opac, depths, feats, extents, dim, splats, starts, counts,
                 {num_views, width, height, tile_size, tiles_x, tiles_y}, nthreads, out_f, out_d, out_a, top_id, top_w,
                 final_T, last);
  });
}

OVR_EXPORT void ovr_forward_f64(OVR_ARGS(double), double* out_f, double* out_d, double* out_a, int64_t* top_id,
                                double* top_w, double* final_T, int32_t* last) {
  dispatch_channels(dim, [&](auto ct) {
  forward<double, decltype(ct)::value>(means, conics, opac, depths, feats, extents, dim, splats, starts, counts,
                  {num_views, width, height, tile_size, tiles_x, tiles_y}, nthreads, out_f, out_d, out_a, top_id,
                  top_w, final_T, last);
  });
}

OVR_EXPORT void ovr_backward_f32(OVR_ARGS(float), const float* g_f, const float* g_d, const float* g_a,
                                 const float* final_T, const int32_t* last, float* pair_grad) {
  dispatch_channels(dim, [&](auto ct) {
  backward<float, decltype(ct)::value>(means, conics, opac, depths, feats, extents, dim, splats, starts, counts,
                  {num_views, width, height, tile_size, tiles_x, tiles_y}, nthreads, g_f, g_d, g_a, final_T, last,
                  pair_grad);
  });
}

OVR_EXPORT void ovr_backward_f64(OVR_ARGS(double), const double* g_f, const double* g_d, const double* g_a,
                                 const double* final_T, const int32_t* last, double* pair_grad) {
  dispatch_channels(dim, [&](auto ct) {
  backward<double, decltype(ct)::value>(means, conics, opac, depths, feats, extents, dim, splats, starts, counts,
                   {num_views, width, height, tile_size, tiles_x, tiles_y}, nthreads, g_f, g_d, g_a, final_T, last,
                   pair_grad);
  });
}
