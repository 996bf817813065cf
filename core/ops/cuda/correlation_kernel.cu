// CUDA kernels of d3flow::corr_index / alt_corr (forward and backward) and alt_corr_levels (forward), registered for the CUDA dispatch key.
// One thread per source pixel; same window arithmetic as the CPU kernels (correlation_window.h). alt_corr_levels has
// two kernels, picked at run time by SetAltCorrLevelsKernel (correlation.h): the warp kernel (default) and the tiled one.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/cuda/CUDAContext.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <torch/library.h>

#include <climits>
#include <type_traits>

#include "core/ops/correlation.h"
#include "core/ops/correlation_impl.h"
#include "core/ops/correlation_window.h"

namespace d3flow {
namespace ops {
namespace {

using detail::CornerWeight;
using detail::MakeWindow;

constexpr int kThreads = 256;

inline int Blocks(int64_t n) { return static_cast<int>((n + kThreads - 1) / kThreads); }

template <typename T>
__device__ T PositionGradDev(const T* g, int64_t plane, int rd, int a, int b, T dx, T dy) {
  T acc = 0;
  for (int i = a - 1; i <= a; ++i) {
    if (i < 0 || i >= rd) continue;
    for (int j = b - 1; j <= b; ++j) {
      if (j < 0 || j >= rd) continue;
      acc += g[(i * rd + j) * plane] * CornerWeight(a, b, i, j, dx, dy);
    }
  }
  return acc;
}

// mode 0: volume lookup (src = volume [N*plane, h2*w2]); mode 1: alt (src = fmap1 [N*plane, C], tgt = fmap2).
template <typename T, bool kAlt>
__global__ void ForwardKernel(const T* __restrict__ src, const T* __restrict__ tgt, const T* __restrict__ crd,
                              T* __restrict__ out, int64_t n, int64_t plane, int h2, int w2, int64_t c, int r) {
  const int64_t p = blockIdx.x * static_cast<int64_t>(blockDim.x) + threadIdx.x;
  if (p >= n * plane) return;
  const int64_t k = p / plane, pix = p % plane;
  int xf, yf;
  T dx, dy;
  if (!MakeWindow<T>(crd[(k * 2) * plane + pix], crd[(k * 2 + 1) * plane + pix], r, h2, w2, &xf, &yf, &dx, &dy))
    return;
  const int rd = 2 * r + 1;
  T* o = out + k * rd * rd * plane + pix;
  for (int a = 0; a <= rd; ++a) {
    const int x1 = xf - r + a;
    if (x1 < 0 || x1 >= w2) continue;
    for (int b = 0; b <= rd; ++b) {
      const int y1 = yf - r + b;
      if (y1 < 0 || y1 >= h2) continue;
      T s = 0;
      if (kAlt) {
        const T* f1 = src + p * c;
        const T* f2 = tgt + ((k * h2 + y1) * w2 + x1) * c;
        for (int64_t ch = 0; ch < c; ++ch) s += f1[ch] * f2[ch];
      } else {
        s = src[p * h2 * w2 + y1 * w2 + x1];
      }
      if (a > 0 && b > 0) o[((a - 1) * rd + (b - 1)) * plane] += s * dx * dy;
      if (a > 0 && b < rd) o[((a - 1) * rd + b) * plane] += s * dx * (T(1) - dy);
      if (a < rd && b > 0) o[(a * rd + (b - 1)) * plane] += s * (T(1) - dx) * dy;
      if (a < rd && b < rd) o[(a * rd + b) * plane] += s * (T(1) - dx) * (T(1) - dy);
    }
  }
}

template <typename T>
__global__ void CorrIndexBackwardKernel(const T* __restrict__ g, const T* __restrict__ crd, T* __restrict__ gvol,
                                        int64_t n, int64_t plane, int h2, int w2, int r) {
  const int64_t p = blockIdx.x * static_cast<int64_t>(blockDim.x) + threadIdx.x;
  if (p >= n * plane) return;
  const int64_t k = p / plane, pix = p % plane;
  int xf, yf;
  T dx, dy;
  if (!MakeWindow<T>(crd[(k * 2) * plane + pix], crd[(k * 2 + 1) * plane + pix], r, h2, w2, &xf, &yf, &dx, &dy))
    return;
  const int rd = 2 * r + 1;
  const T* gp = g + k * rd * rd * plane + pix;
  for (int a = 0; a <= rd; ++a) {
    const int x1 = xf - r + a;
    if (x1 < 0 || x1 >= w2) continue;
    for (int b = 0; b <= rd; ++b) {
      const int y1 = yf - r + b;
      if (y1 < 0 || y1 >= h2) continue;
      gvol[p * h2 * w2 + y1 * w2 + x1] += PositionGradDev(gp, plane, rd, a, b, dx, dy);  // own slice: no race
    }
  }
}

template <typename T>
__global__ void AltCorrBackwardKernel(const T* __restrict__ g, const T* __restrict__ f1, const T* __restrict__ f2,
                                      const T* __restrict__ crd, T* __restrict__ g1, T* __restrict__ g2, int64_t n,
                                      int64_t plane, int h2, int w2, int64_t c, int r) {
  const int64_t p = blockIdx.x * static_cast<int64_t>(blockDim.x) + threadIdx.x;
  if (p >= n * plane) return;
  const int64_t k = p / plane, pix = p % plane;
  int xf, yf;
  T dx, dy;
  if (!MakeWindow<T>(crd[(k * 2) * plane + pix], crd[(k * 2 + 1) * plane + pix], r, h2, w2, &xf, &yf, &dx, &dy))
    return;
  const int rd = 2 * r + 1;
  const T* gp = g + k * rd * rd * plane + pix;
  for (int a = 0; a <= rd; ++a) {
    const int x1 = xf - r + a;
    if (x1 < 0 || x1 >= w2) continue;
    for (int b = 0; b <= rd; ++b) {
      const int y1 = yf - r + b;
      if (y1 < 0 || y1 >= h2) continue;
      const T gpos = PositionGradDev(gp, plane, rd, a, b, dx, dy);
      if (gpos == T(0)) continue;
      const int64_t off = ((k * h2 + y1) * w2 + x1) * c;
      for (int64_t ch = 0; ch < c; ++ch) {
        g1[p * c + ch] += gpos * f2[off + ch];
        atomicAdd(g2 + off + ch, gpos * f1[p * c + ch]);  // target pixels are shared between source pixels
      }
    }
  }
}

at::Tensor CorrIndexCuda(const at::Tensor& volume_in, const at::Tensor& coords_in, int64_t radius) {
  detail::CheckCorrIndexArgs(volume_in, coords_in, radius);
  TORCH_CHECK(volume_in.is_cuda(), "corr_index (CUDA): volume must be a CUDA tensor");
  c10::cuda::CUDAGuard guard(volume_in.device());
  const int64_t n = volume_in.size(0), plane = volume_in.size(1) * volume_in.size(2);
  const int h2 = volume_in.size(3), w2 = volume_in.size(4), rd = 2 * radius + 1;
  auto out = at::zeros({n, rd, rd, volume_in.size(1), volume_in.size(2)}, volume_in.options());
  if (out.numel() == 0 || volume_in.numel() == 0) return out;
  auto volume = volume_in.contiguous(), coords = coords_in.contiguous();
  auto stream = at::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES(volume.scalar_type(), "corr_index_cuda", [&] {
    ForwardKernel<scalar_t, false><<<Blocks(n * plane), kThreads, 0, stream>>>(
        volume.data_ptr<scalar_t>(), nullptr, coords.data_ptr<scalar_t>(), out.data_ptr<scalar_t>(), n, plane, h2,
        w2, 0, radius);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  });
  return out;
}

at::Tensor CorrIndexBackwardCuda(const at::Tensor& grad_in, const at::Tensor& coords_in, int64_t radius,
                                 int64_t h2, int64_t w2) {
  detail::CheckCorrIndexBackwardArgs(grad_in, coords_in, radius, h2, w2);
  TORCH_CHECK(grad_in.is_cuda(), "corr_index_backward (CUDA): grad must be a CUDA tensor");
  c10::cuda::CUDAGuard guard(grad_in.device());
  const int64_t n = grad_in.size(0), plane = grad_in.size(3) * grad_in.size(4);
  auto gvol = at::zeros({n, grad_in.size(3), grad_in.size(4), h2, w2}, grad_in.options());
  if (gvol.numel() == 0) return gvol;
  auto grad = grad_in.contiguous(), coords = coords_in.contiguous();
  auto stream = at::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES(grad.scalar_type(), "corr_index_backward_cuda", [&] {
    CorrIndexBackwardKernel<scalar_t><<<Blocks(n * plane), kThreads, 0, stream>>>(
        grad.data_ptr<scalar_t>(), coords.data_ptr<scalar_t>(), gvol.data_ptr<scalar_t>(), n, plane,
        static_cast<int>(h2), static_cast<int>(w2), radius);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  });
  return gvol;
}

at::Tensor AltCorrCuda(const at::Tensor& fmap1_in, const at::Tensor& fmap2_in, const at::Tensor& coords_in,
                       int64_t radius) {
  detail::CheckAltCorrArgs(fmap1_in, fmap2_in, coords_in, radius);
  TORCH_CHECK(fmap1_in.is_cuda(), "alt_corr (CUDA): fmap1 must be a CUDA tensor");
  c10::cuda::CUDAGuard guard(fmap1_in.device());
  const int64_t n = fmap1_in.size(0), plane = fmap1_in.size(1) * fmap1_in.size(2), c = fmap1_in.size(3);
  const int h2 = fmap2_in.size(1), w2 = fmap2_in.size(2), rd = 2 * radius + 1;
  auto out = at::zeros({n, rd, rd, fmap1_in.size(1), fmap1_in.size(2)}, fmap1_in.options());
  if (out.numel() == 0 || fmap2_in.numel() == 0) return out;
  auto f1 = fmap1_in.contiguous(), f2 = fmap2_in.contiguous(), coords = coords_in.contiguous();
  auto stream = at::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES(f1.scalar_type(), "alt_corr_cuda", [&] {
    ForwardKernel<scalar_t, true><<<Blocks(n * plane), kThreads, 0, stream>>>(
        f1.data_ptr<scalar_t>(), f2.data_ptr<scalar_t>(), coords.data_ptr<scalar_t>(), out.data_ptr<scalar_t>(), n,
        plane, h2, w2, c, radius);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  });
  return out;
}

std::tuple<at::Tensor, at::Tensor> AltCorrBackwardCuda(const at::Tensor& grad_in, const at::Tensor& fmap1_in,
                                                       const at::Tensor& fmap2_in, const at::Tensor& coords_in,
                                                       int64_t radius) {
  detail::CheckAltCorrArgs(fmap1_in, fmap2_in, coords_in, radius);
  TORCH_CHECK(fmap1_in.is_cuda(), "alt_corr_backward (CUDA): fmap1 must be a CUDA tensor");
  c10::cuda::CUDAGuard guard(fmap1_in.device());
  const int64_t n = fmap1_in.size(0), plane = fmap1_in.size(1) * fmap1_in.size(2), c = fmap1_in.size(3);
  const int h2 = fmap2_in.size(1), w2 = fmap2_in.size(2), rd = 2 * radius + 1;
  TORCH_CHECK(grad_in.dim() == 5 && grad_in.size(0) == n && grad_in.size(1) == rd && grad_in.size(2) == rd,
              "grad must be [N, 2r+1, 2r+1, h1, w1], got ", grad_in.sizes());
  auto g1 = at::zeros_like(fmap1_in, at::MemoryFormat::Contiguous);
  auto g2 = at::zeros_like(fmap2_in, at::MemoryFormat::Contiguous);
  if (grad_in.numel() == 0 || fmap2_in.numel() == 0) return {g1, g2};
  auto grad = grad_in.contiguous(), f1 = fmap1_in.contiguous(), f2 = fmap2_in.contiguous();
  auto coords = coords_in.contiguous();
  auto stream = at::cuda::getCurrentCUDAStream();
  AT_DISPATCH_FLOATING_TYPES(f1.scalar_type(), "alt_corr_backward_cuda", [&] {
    AltCorrBackwardKernel<scalar_t><<<Blocks(n * plane), kThreads, 0, stream>>>(
        grad.data_ptr<scalar_t>(), f1.data_ptr<scalar_t>(), f2.data_ptr<scalar_t>(), coords.data_ptr<scalar_t>(),
        g1.data_ptr<scalar_t>(), g2.data_ptr<scalar_t>(), n, plane, h2, w2, c, radius);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  });
  return {g1, g2};
}


// alt_corr_levels: one warp per (edge, source pixel), all levels in one launch. The lanes split the C channels
// (coalesced 128-byte reads of each target pixel's features), a shuffle reduction gives each of the (2r+2)^2 taps,
// the taps go to shared memory, and the lanes write the (2r+1)^2 bilinear window entries of the level directly
// into the output's [B, E, L*(2r+1)^2, h, w] layout.
constexpr int kLevelsWarps = 4;
constexpr int kLevelsMaxTaps = (2 * kAltCorrLevelsMaxRadius + 2) * (2 * kAltCorrLevelsMaxRadius + 2);
constexpr int kLevelsMaxPerLane = kAltCorrLevelsMaxChannels / 32;

template <typename S>
struct LevelTable {
  const S* ptr[kAltCorrLevelsMaxLevels];
  int h[kAltCorrLevelsMaxLevels];
  int w[kAltCorrLevelsMaxLevels];
};

// S: the levels' storage type (float16 for the half-storage lookup), T: the arithmetic, coords and output type.
template <typename S, typename T>
__global__ void AltCorrLevelsKernel(LevelTable<S> lv, int nl, const T* __restrict__ crd,
                                    const int64_t* __restrict__ ii, const int64_t* __restrict__ jj,
                                    T* __restrict__ out, int64_t ne, int64_t nf, int64_t plane, int c, int r,
                                    int64_t total) {
  __shared__ T taps[kLevelsWarps][kLevelsMaxTaps];
  const int warp = threadIdx.x / 32, lane = threadIdx.x % 32;
  const int64_t p = static_cast<int64_t>(blockIdx.x) * kLevelsWarps + warp;
  if (p >= total) return;  // uniform per warp
  const int64_t be = p / plane, pix = p % plane, b = be / ne, e = be % ne;
  const int64_t fi = ii[e], fj = jj[e];
  CUDA_KERNEL_ASSERT(fi >= 0 && fi < nf && fj >= 0 && fj < nf);
  const int rd = 2 * r + 1, np = rd + 1, nk = (c + 31) / 32;
  T f1[kLevelsMaxPerLane];
  const S* src = lv.ptr[0] + ((b * nf + fi) * plane + pix) * c;
#pragma unroll
  for (int k = 0; k < kLevelsMaxPerLane; ++k) {
    const int ch = lane + 32 * k;
    f1[k] = (k < nk && ch < c) ? static_cast<T>(src[ch]) : T(0);
  }
  const T x0 = crd[p * 2], y0 = crd[p * 2 + 1];
  T* tp = taps[warp];
  for (int l = 0; l < nl; ++l) {
    const int h2 = lv.h[l], w2 = lv.w[l];
    T* ol = out + (be * nl + l) * rd * rd * plane + pix;
    const T sc = static_cast<T>(1 << l);
    int xf = 0, yf = 0;
    T dx = 0, dy = 0;
    if (!MakeWindow<T>(x0 / sc, y0 / sc, r, h2, w2, &xf, &yf, &dx, &dy)) {
      for (int q = lane; q < rd * rd; q += 32) ol[q * plane] = T(0);
      continue;
    }
    const S* tgt = lv.ptr[l] + (b * nf + fj) * static_cast<int64_t>(h2) * w2 * c;
    for (int q = 0; q < np * np; ++q) {
      const int x1 = xf - r + q / np, y1 = yf - r + q % np;
      T s = 0;
      if (x1 >= 0 && x1 < w2 && y1 >= 0 && y1 < h2) {  // uniform per warp
        const S* t = tgt + (static_cast<int64_t>(y1) * w2 + x1) * c;
#pragma unroll
        for (int k = 0; k < kLevelsMaxPerLane; ++k) {
          const int ch = lane + 32 * k;
          if (k < nk && ch < c) s += f1[k] * static_cast<T>(t[ch]);
        }
#pragma unroll
        for (int off = 16; off > 0; off >>= 1) s += __shfl_xor_sync(0xffffffffu, s, off);
      }
      if (lane == 0) tp[q] = s;
    }
    __syncwarp();
    const T ux = T(1) - dx, uy = T(1) - dy;
    for (int q = lane; q < rd * rd; q += 32) {
      const int i = q / rd, j = q % rd;
      T acc = tp[i * np + j] * ux * uy;
      acc += tp[i * np + j + 1] * ux * dy;
      acc += tp[(i + 1) * np + j] * dx * uy;
      acc += tp[(i + 1) * np + j + 1] * dx * dy;
      ol[q * plane] = acc;
    }
    __syncwarp();
  }
}

// alt_corr_levels, tiled (SetAltCorrLevelsKernel("tiled"), float32 arithmetic): one block of 256 threads per (batch,
// edge, 4x8 tile of source pixels), all levels. Per level, warp 0 computes the tile's 32 windows and the union of
// their (2r+2)^2 target positions clipped to the target map; when the union has at most kTiledMaxBox pixels (smooth
// flow: ~15x11 at level 0 for r = 3) the target features of the union are staged through shared memory in chunks of
// 16 channels, each read once per tile, instead of once per tap as in the warp kernel. Each source pixel has 8
// threads; each thread owns ceil((2r+2)^2 / 8) of its taps and accumulates their dot products in registers (no
// reductions), reading the source pixel's chunk as a broadcast and each tap's chunk with float4 loads (the row stride
// 20 floats puts 8 consecutive target pixels on 8 distinct bank quads). A tile whose union is larger (incoherent
// flow, borders of moving objects) takes its taps' chunks from global memory instead. Then the taps go to shared
// memory and the (2r+1)^2 bilinear window entries to the output, coalesced along the tile's rows.
constexpr int kTileX = 8, kTileY = 4, kTilePix = kTileX * kTileY;  // 32 source pixels: one warp computes the windows
constexpr int kTiledThreads = 256;
constexpr int kTiledGroup = kTiledThreads / kTilePix;  // threads per source pixel
constexpr int kTiledChunk = 16;                        // channels staged per pass
constexpr int kTiledStride = kTiledChunk + 4;          // shared row stride in floats (float4 aligned, no bank conflicts)
constexpr int kTiledMaxBox = 448;                      // staged target pixels per level; the extra row is all zeros
static_assert(kTilePix == 32, "warp 0 computes the tile's windows");
static_assert(kTilePix * kLevelsMaxTaps <= (kTiledMaxBox + 1) * kTiledStride, "the taps reuse the staging buffer");

template <typename S, int R>
__global__ void __launch_bounds__(kTiledThreads, 3)
    AltCorrLevelsTiledKernel(LevelTable<S> lv, int nl, const float* __restrict__ crd, const int64_t* __restrict__ ii,
                             const int64_t* __restrict__ jj, float* __restrict__ out, int64_t ne, int64_t nf, int h,
                             int w, int c, int tiles_x, int tiles_per_edge) {
  constexpr int kNp = 2 * R + 2, kRd = 2 * R + 1, kTaps = kNp * kNp;
  constexpr int kPerThread = (kTaps + kTiledGroup - 1) / kTiledGroup;
  __shared__ __align__(16) float s_src[kTilePix * kTiledStride];
  __shared__ __align__(16) float s_tgt[(kTiledMaxBox + 1) * kTiledStride];  // then the taps [kTilePix][kTaps]
  __shared__ int s_xf[kTilePix], s_yf[kTilePix], s_state[kTilePix];  // state 0: outside the grid, 1: zero window
  __shared__ float s_dx[kTilePix], s_dy[kTilePix];
  __shared__ int s_box[5];  // union x0, y0, width, height; mode 1: staged, 0: global reads, -1: no tap in the target

  const int t = threadIdx.x;
  const int64_t be = blockIdx.x / tiles_per_edge;
  const int tile = static_cast<int>(blockIdx.x % tiles_per_edge);
  const int tx0 = (tile % tiles_x) * kTileX, ty0 = (tile / tiles_x) * kTileY;
  const int64_t b = be / ne, e = be % ne;
  const int64_t fi = ii[e], fj = jj[e];
  CUDA_KERNEL_ASSERT(fi >= 0 && fi < nf && fj >= 0 && fj < nf);
  const int64_t plane = static_cast<int64_t>(h) * w;
  const int pl = t / kTiledGroup, g = t % kTiledGroup;  // this thread's source pixel in the tile, its place there
  const int px = tx0 + pl % kTileX, py = ty0 + pl / kTileX;
  const bool in_grid = px < w && py < h;
  const S* src = lv.ptr[0] + (b * nf + fi) * plane * c;
  for (int l = 0; l < nl; ++l) {
    const int h2 = lv.h[l], w2 = lv.w[l];
    if (t < kTilePix) {
      const int qx = tx0 + t % kTileX, qy = ty0 + t / kTileX;
      int state = 0, xf = 0, yf = 0;
      float dx = 0, dy = 0;
      int lo_x = INT_MAX, lo_y = INT_MAX, hi_x = INT_MIN, hi_y = INT_MIN;
      if (qx < w && qy < h) {
        const int64_t p = be * plane + static_cast<int64_t>(qy) * w + qx;
        const float sc = static_cast<float>(1 << l);
        state = MakeWindow<float>(crd[p * 2] / sc, crd[p * 2 + 1] / sc, R, h2, w2, &xf, &yf, &dx, &dy) ? 2 : 1;
        if (state == 1) xf = yf = 0, dx = dy = 0;
        if (state == 2) {
          const int ax = max(xf - R, 0), bx = min(xf + R + 1, w2 - 1);
          const int ay = max(yf - R, 0), by = min(yf + R + 1, h2 - 1);
          if (ax <= bx && ay <= by) lo_x = ax, hi_x = bx, lo_y = ay, hi_y = by;
        }
      }
      s_state[t] = state, s_xf[t] = xf, s_yf[t] = yf, s_dx[t] = dx, s_dy[t] = dy;
#pragma unroll
      for (int off = 16; off > 0; off >>= 1) {
        lo_x = min(lo_x, __shfl_xor_sync(0xffffffffu, lo_x, off));
        lo_y = min(lo_y, __shfl_xor_sync(0xffffffffu, lo_y, off));
        hi_x = max(hi_x, __shfl_xor_sync(0xffffffffu, hi_x, off));
        hi_y = max(hi_y, __shfl_xor_sync(0xffffffffu, hi_y, off));
      }
      if (t == 0) {
        const bool empty = lo_x > hi_x;
        const int bw = empty ? 0 : hi_x - lo_x + 1, bh = empty ? 0 : hi_y - lo_y + 1;
        s_box[0] = lo_x, s_box[1] = lo_y, s_box[2] = bw, s_box[3] = bh;
        s_box[4] = empty ? -1 : (bw * bh <= kTiledMaxBox ? 1 : 0);
      }
    }
    __syncthreads();
    const int bx0 = s_box[0], by0 = s_box[1], bw = s_box[2], bh = s_box[3], mode = s_box[4];
    float* ol = out + (be * nl + l) * kRd * kRd * plane;
    if (mode >= 0) {
      const int nbox = bw * bh;
      const int st = s_state[pl], xf = s_xf[pl], yf = s_yf[pl];
      const S* tgt = lv.ptr[l] + (b * nf + fj) * static_cast<int64_t>(h2) * w2 * c;
      // Tap k of this thread: linear index g + 8k over (row offset, column offset), columns fastest, so that the
      // 8 threads of a pixel read 8 consecutive target pixels. Staged: the row offset in s_tgt (the zero row for a
      // tap outside the target); global: the element offset in the target map (-1 outside).
      int off[kPerThread];
#pragma unroll
      for (int k = 0; k < kPerThread; ++k) {
        const int lin = g + kTiledGroup * k, a = lin % kNp, bb = lin / kNp;
        const int x1 = xf - R + a, y1 = yf - R + bb;
        const bool ok = in_grid && st == 2 && lin < kTaps && x1 >= 0 && x1 < w2 && y1 >= 0 && y1 < h2;
        if (mode == 1) off[k] = (ok ? (y1 - by0) * bw + (x1 - bx0) : nbox) * kTiledStride;
        else off[k] = ok ? (y1 * w2 + x1) * c : -1;
      }
      float acc[kPerThread];
#pragma unroll
      for (int k = 0; k < kPerThread; ++k) acc[k] = 0.f;
      for (int c0 = 0; c0 < c; c0 += kTiledChunk) {
        #pragma unroll 1
        for (int idx = t; idx < kTilePix * kTiledChunk; idx += kTiledThreads) {
          const int p = idx / kTiledChunk, ch = idx % kTiledChunk;
          const int qx = tx0 + p % kTileX, qy = ty0 + p / kTileX;
          float v = 0.f;
          if (qx < w && qy < h && c0 + ch < c)
            v = static_cast<float>(src[(static_cast<int64_t>(qy) * w + qx) * c + c0 + ch]);
          s_src[p * kTiledStride + ch] = v;
        }
        if (mode == 1) {
          #pragma unroll 1
          for (int idx = t; idx < (nbox + 1) * kTiledChunk; idx += kTiledThreads) {
            const int q = idx / kTiledChunk, ch = idx % kTiledChunk;
            float v = 0.f;
            if (q < nbox && c0 + ch < c) {
              const int y = by0 + q / bw, x = bx0 + q % bw;
              v = static_cast<float>(tgt[(static_cast<int64_t>(y) * w2 + x) * c + c0 + ch]);
            }
            s_tgt[q * kTiledStride + ch] = v;
          }
        }
        __syncthreads();
        const float* sp = s_src + pl * kTiledStride;
        if (mode == 1) {
#pragma unroll 1
          for (int ch = 0; ch < kTiledChunk; ch += 4) {
            const float4 sv = *reinterpret_cast<const float4*>(sp + ch);
#pragma unroll
            for (int k = 0; k < kPerThread; ++k) {
              const float4 tv = *reinterpret_cast<const float4*>(s_tgt + off[k] + ch);
              float a = acc[k];
              a += sv.x * tv.x;
              a += sv.y * tv.y;
              a += sv.z * tv.z;
              a += sv.w * tv.w;
              acc[k] = a;
            }
          }
        } else {
          const int nch = min(kTiledChunk, c - c0);
#pragma unroll
          for (int k = 0; k < kPerThread; ++k) {
            if (off[k] < 0) continue;
            const S* tp = tgt + off[k] + c0;
            float a = acc[k];
            #pragma unroll 1
            for (int ch = 0; ch < nch; ++ch) a += sp[ch] * static_cast<float>(tp[ch]);
            acc[k] = a;
          }
        }
        __syncthreads();
      }
      float* taps = s_tgt;  // every thread is past the last chunk's barrier: the staging buffer is free
#pragma unroll
      for (int k = 0; k < kPerThread; ++k) {
        const int lin = g + kTiledGroup * k;
        if (lin < kTaps) taps[pl * kTaps + (lin % kNp) * kNp + lin / kNp] = acc[k];
      }
      __syncthreads();
    }
    for (int idx = t; idx < kTilePix * kRd * kRd; idx += kTiledThreads) {
      const int q = idx / kTilePix, p = idx % kTilePix;
      const int qx = tx0 + p % kTileX, qy = ty0 + p / kTileX;
      if (qx >= w || qy >= h) continue;
      float v = 0.f;
      if (mode >= 0 && s_state[p] == 2) {
        const int i = q / kRd, j = q % kRd;
        const float dx = s_dx[p], dy = s_dy[p], ux = 1.f - dx, uy = 1.f - dy;
        const float* tp = s_tgt + p * kTaps;
        v = tp[i * kNp + j] * ux * uy;
        v += tp[i * kNp + j + 1] * ux * dy;
        v += tp[(i + 1) * kNp + j] * dx * uy;
        v += tp[(i + 1) * kNp + j + 1] * dx * dy;
      }
      ol[q * plane + static_cast<int64_t>(qy) * w + qx] = v;
    }
    __syncthreads();  // the next level rewrites the windows, the union and the buffers
  }
}

template <typename S, int R>
void LaunchTiled(const LevelTable<S>& table, int nl, const at::Tensor& coords, const at::Tensor& ii,
                 const at::Tensor& jj, at::Tensor& out, int64_t nb, int64_t ne, int64_t nf, int h, int w, int c,
                 cudaStream_t stream) {
  const int tiles_x = (w + kTileX - 1) / kTileX, tiles_y = (h + kTileY - 1) / kTileY;
  const int64_t blocks = nb * ne * tiles_x * tiles_y;
  TORCH_CHECK(blocks <= 0x7fffffff, "alt_corr_levels (tiled): too many tiles, ", blocks);
  AltCorrLevelsTiledKernel<S, R><<<static_cast<unsigned>(blocks), kTiledThreads, 0, stream>>>(
      table, nl, coords.data_ptr<float>(), ii.data_ptr<int64_t>(), jj.data_ptr<int64_t>(), out.data_ptr<float>(), ne,
      nf, h, w, c, tiles_x, tiles_x * tiles_y);
  C10_CUDA_KERNEL_LAUNCH_CHECK();
}

at::Tensor AltCorrLevelsCuda(at::TensorList levels, const at::Tensor& coords_in, const at::Tensor& ii_in,
                             const at::Tensor& jj_in, int64_t radius) {
  detail::CheckAltCorrLevelsArgs(levels, coords_in, ii_in, jj_in, radius);
  const at::Tensor& l0 = levels[0];
  TORCH_CHECK(l0.is_cuda(), "alt_corr_levels (CUDA): the levels must be CUDA tensors");
  c10::cuda::CUDAGuard guard(l0.device());
  const int64_t nb = l0.size(0), nf = l0.size(1), h = l0.size(2), w = l0.size(3), c = l0.size(4);
  const int64_t ne = ii_in.size(0), nl = static_cast<int64_t>(levels.size()), plane = h * w;
  const int64_t rd = 2 * radius + 1;
  // The coords' dtype: float32 for float16 levels (half storage), the levels' otherwise.
  auto out = at::empty({nb, ne, nl * rd * rd, h, w}, l0.options().dtype(coords_in.scalar_type()));
  if (out.numel() == 0) return out;
  auto coords = coords_in.contiguous(), ii = ii_in.contiguous(), jj = jj_in.contiguous();
  const int64_t total = nb * ne * plane;
  auto stream = at::cuda::getCurrentCUDAStream();
  auto launch = [&](auto storage_tag, auto compute_tag) {
    using storage_t = decltype(storage_tag);
    using scalar_t = decltype(compute_tag);
    LevelTable<storage_t> table{};
    for (int64_t l = 0; l < nl; ++l) {
      table.ptr[l] = levels[l].data_ptr<storage_t>();
      table.h[l] = static_cast<int>(levels[l].size(2));
      table.w[l] = static_cast<int>(levels[l].size(3));
    }
    if constexpr (std::is_same_v<scalar_t, float>) {
      if (detail::AltCorrLevelsTiled()) {
        const int ih = static_cast<int>(h), iw = static_cast<int>(w), ic = static_cast<int>(c), il = static_cast<int>(nl);
        switch (radius) {
          case 0: LaunchTiled<storage_t, 0>(table, il, coords, ii, jj, out, nb, ne, nf, ih, iw, ic, stream); break;
          case 1: LaunchTiled<storage_t, 1>(table, il, coords, ii, jj, out, nb, ne, nf, ih, iw, ic, stream); break;
          case 2: LaunchTiled<storage_t, 2>(table, il, coords, ii, jj, out, nb, ne, nf, ih, iw, ic, stream); break;
          case 3: LaunchTiled<storage_t, 3>(table, il, coords, ii, jj, out, nb, ne, nf, ih, iw, ic, stream); break;
          default: LaunchTiled<storage_t, 4>(table, il, coords, ii, jj, out, nb, ne, nf, ih, iw, ic, stream); break;
        }
        return;
      }
    }
    const int64_t blocks = (total + kLevelsWarps - 1) / kLevelsWarps;
    AltCorrLevelsKernel<storage_t, scalar_t><<<static_cast<unsigned>(blocks), kLevelsWarps * 32, 0, stream>>>(
        table, static_cast<int>(nl), coords.data_ptr<scalar_t>(), ii.data_ptr<int64_t>(), jj.data_ptr<int64_t>(),
        out.data_ptr<scalar_t>(), ne, nf, plane, static_cast<int>(c), static_cast<int>(radius), total);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
  };
  if (l0.scalar_type() == at::kHalf) {
    launch(at::Half(), float());  // float16 storage, float32 arithmetic (CheckAltCorrLevelsArgs: float32 coords)
  } else {
    AT_DISPATCH_FLOATING_TYPES(l0.scalar_type(), "alt_corr_levels_cuda", [&] { launch(scalar_t(), scalar_t()); });
  }
  return out;
}

}  // namespace

TORCH_LIBRARY_IMPL(d3flow, CUDA, m) {
  m.impl("corr_index", TORCH_FN(CorrIndexCuda));
  m.impl("corr_index_backward", TORCH_FN(CorrIndexBackwardCuda));
  m.impl("alt_corr", TORCH_FN(AltCorrCuda));
  m.impl("alt_corr_backward", TORCH_FN(AltCorrBackwardCuda));
  m.impl("alt_corr_levels", TORCH_FN(AltCorrLevelsCuda));
}

}  // namespace ops
}  // namespace d3flow
