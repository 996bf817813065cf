// Internal to core/ops: the bilinear lookup window shared by the CPU and CUDA kernels (host/device inline), so
// both backends implement exactly one definition of the sampling (see correlation.h for the layout).
#pragma once

#include <cmath>

#include <c10/macros/Macros.h>

namespace d3flow {
namespace ops {
namespace detail {

// The (2r+2) x (2r+2) integer target positions around (x, y) whose values enter the window: position (a, b),
// a, b in [0, 2r+1], is pixel (xf - r + a, yf - r + b). Returns false (window all zero) for non-finite
// coordinates or a window that misses the w2 x h2 target entirely.
template <typename T>
C10_HOST_DEVICE inline bool MakeWindow(T x, T y, int r, int h2, int w2, int* xf, int* yf, T* dx, T* dy) {
  if (!((x - x) == T(0)) || !((y - y) == T(0))) return false;  // NaN or inf
  const double fx = ::floor(static_cast<double>(x));
  const double fy = ::floor(static_cast<double>(y));
  if (fx + r + 1 < 0 || fy + r + 1 < 0 || fx - r > w2 || fy - r > h2) return false;
  *xf = static_cast<int>(fx);
  *yf = static_cast<int>(fy);
  *dx = x - static_cast<T>(fx);
  *dy = y - static_cast<T>(fy);
  return true;
}

// Bilinear weight with which integer position (a, b) enters output window entry (i, j): a in {i, i+1},
// b in {j, j+1}; zero otherwise.
template <typename T>
C10_HOST_DEVICE inline T CornerWeight(int a, int b, int i, int j, T dx, T dy) {
  const T wx = (a == i) ? (T(1) - dx) : (a == i + 1 ? dx : T(0));
  const T wy = (b == j) ? (T(1) - dy) : (b == j + 1 ? dy : T(0));
  return wx * wy;
}

}  // namespace detail
}  // namespace ops
}  // namespace d3flow
