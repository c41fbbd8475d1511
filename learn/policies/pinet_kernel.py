"""PI-Net's planner rollout and its training gradient as compiled C kernels (the fast path).

:func:`path_costs` computes what :func:`octoolbox_learn.policies.pinet.rollout_costs`
computes (the sum over the horizon of the cost layer's sigmoids, see
:class:`octoolbox_learn.policies.pinet._Rollout`) and its product with the cost's output
weights, the path cost, but fuses the whole rollout: groups of a few rows are carried
through all ``H`` steps at once, their state held in buffers of a few kB that stay in the L1
cache. Each row reads its own ``(H, nu)`` blocks of the sequences where the caller has them
(``V``, or a baseline ``U`` and perturbations ``D`` with ``V = U + D``: the torch path's
addition, bit for bit) and builds its step inputs ``[v_j, v_{j+1}, 1]`` (with the paper's
cost inputs ``[v_j, v_{j+1}, eps_j, j / (H - 1), 1]``) and its first pre-activation
``a0 + 2 v_0 Wu`` itself, so neither ``V`` nor the torch path's ``a1`` and ``(H, N, c)``
``Vc`` (:func:`octoolbox_learn.policies.pinet.rollout_inputs`) is formed. Each step's
product ``X_j Waug`` is computed by a register-tiled SIMD micro-kernel whose accumulators go
through the sigmoid (a polynomial ``exp`` and, with AVX-512, ``vscalefps`` and a refined
reciprocal estimate) straight into the next step's input; each row's costs are summed over
the steps in the same buffers and dotted with the output weights at the end. The ``(B K,)``
path costs are all that is written, and there is no per-step call overhead.

Precision: products are float32 fused multiply-adds in another order than the BLAS's, and
the sigmoid is within a few float32 ulps of torch's, so results equal the torch path's to
float32 rounding. With ``bf16`` the kernel emulates the torch path's bfloat16 rollout in
float32 arithmetic: the weights, the step inputs, every pre-activation and
every stored activation are rounded to bfloat16 (round to nearest even) where the torch path
stores them in bfloat16, the products of bfloat16 values are exact in float32 and the sums
are float32, as a bfloat16 GEMM's are. A pre-activation within a float32 rounding of a
bfloat16 tie may round the other way, so bfloat16 results differ from the torch path's within
bfloat16 precision. This is the fast path for bfloat16 only where the CPU lacks native
bfloat16 products (there the torch path is emulated and slow).

Training: :func:`rollout_sums` and :func:`rollout_grads` are
:class:`octoolbox_learn.policies.pinet._Rollout`'s forward and backward on the rollout's inputs
``(a1, Vc)`` (autograd keeps forming them, and carries their gradients on to the parameters).
The forward keeps nothing; the backward rolls each group of rows out again through the same
micro-kernel, keeping the group's activations (``H`` steps of a few rows, a few hundred kB),
then carries the group back through the horizon: the cost and state gradients through the
sigmoids, the state gradient's product with ``Waug[:n]^T`` fused with the next sigmoid's
derivative, and the input gradient ``gVc``. The weight gradient ``X_j^T G_j`` of all the
group's steps is one register-tiled product per group, summed per thread in float32. A second
forward costs less than storing and reloading the ``(H, N, n + m)`` activations (65 MB at the
paper's training size) would.

The kernels are built with :func:`octoolbox.lowering.compile.source_library` (the toolbox's
compiler lookup and on-disk cache) through the loader of :mod:`octoolbox.lowering.native`,
with its flags (``-O3 -march=native``, no fast-math), with OpenMP where the compiler has
it, on first use; :func:`kernel` (:func:`train_kernel`) is ``None`` where it cannot be built (no
compiler, a failed build: a one-line notice on stderr), and the caller then runs the torch
path.
"""

from __future__ import annotations

import ctypes
import functools

import torch

TILE = 64  # columns of one packed weight tile (the C source's TW)

COMMON = r"""/* PI-Net's rollout kernels: octoolbox_learn.policies.pinet_kernel */
#include <math.h>
#include <stdint.h>
#include <string.h>
#if defined(__AVX512F__)
#include <immintrin.h>
#define VL 16
#define NV 4
#elif defined(__AVX__)
#define VL 8
#define NV 2
#else
#define VL 4
#define NV 2
#endif
#define RB 6             /* rows carried through the horizon together */
#define TW 64            /* columns of a packed weight tile */
#define SW (VL * NV)     /* columns of one micro-kernel call */

typedef float V __attribute__((vector_size(VL * 4)));
typedef int32_t VI __attribute__((vector_size(VL * 4)));
typedef float VU __attribute__((vector_size(VL * 4), aligned(4)));  /* unaligned access */

static inline V vsplat(float x) { return x - (V){0}; }  /* x - 0 is x, -0 included */

static inline V vround_bf16(V x) {  /* to the nearest bfloat16, ties to even */
  VI b = (VI)x;
  return (V)((b + 0x7fff + ((b >> 16) & 1)) & (int32_t)0xffff0000);
}

static inline float round_bf16(float x) {
  uint32_t b;
  memcpy(&b, &x, 4);
  b = (b + 0x7fffu + ((b >> 16) & 1u)) & 0xffff0000u;
  memcpy(&x, &b, 4);
  return x;
}

#if defined(__AVX512F__)
/* 1 / (1 + exp(-x)) in 17 instructions: x clamped to [-88, 88] (exp stays finite;
   sigmoid(-88) is 6e-39, sigmoid(88) is 1; NaN, the second operand of max and min, passes
   through), exp(-x) = 2^k exp(-r) with
   k = round(-x log2 e) (the 1.5 * 2^23 rounding trick), r = x + k ln 2 (in two parts),
   exp(-r) a degree-6 minimax polynomial on |r| <= ln 2 / 2 (relative error 2e-9), 2^k by
   vscalefps, then a reciprocal estimate refined by one Newton step (relative error 2^-28):
   within a few float32 ulps of 1 / (1 + exp(-x)). */
static inline V vsigmoid(V x) {
  static const float c[7] = {1.3838107697665691e-3f, -8.375038392841816e-3f,
                             4.166821017861366e-2f, -1.6666416823863983e-1f,
                             4.9999991059303284e-1f, -1.0f, 1.0f};  /* r^6 .. r^0 */
  const __m512 magic = _mm512_set1_ps(12582912.0f), one = _mm512_set1_ps(1.0f);
  __m512 z = _mm512_min_ps(_mm512_set1_ps(88.0f),
                           _mm512_max_ps(_mm512_set1_ps(-88.0f), (__m512)x));
  __m512 k = _mm512_fmadd_ps(z, _mm512_set1_ps(-1.44269504088896341f), magic) - magic;
  __m512 r = _mm512_fmadd_ps(k, _mm512_set1_ps(0.693359375f), z);
  r = _mm512_fmadd_ps(k, _mm512_set1_ps(-2.12194440e-4f), r);
  __m512 p = _mm512_set1_ps(c[0]);
#pragma GCC unroll 8
  for (int i = 1; i < 7; ++i) p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c[i]));
  __m512 d = _mm512_scalef_ps(p, k) + one;
  __m512 y = _mm512_rcp14_ps(d);
  return (V)_mm512_fmadd_ps(y, _mm512_fnmadd_ps(d, y, one), y);
}
#else
static inline V vselect(VI m, V a, V b) { return (V)((m & (VI)a) | (~m & (VI)b)); }

static inline V vexp(V x) {  /* x in [-87, 88]: Cephes' expf, within 2 ulp */
  const V magic = vsplat(12582912.0f);  /* 1.5 * 2^23: adding it rounds to an integer */
  V f = x * 1.44269504088896341f + magic;
  V k = f - magic;
  VI e = (VI)f - (VI)magic;
  V r = x - k * 0.693359375f;
  r = r - k * -2.12194440e-4f;
  V p = vsplat(1.9875691500e-4f);
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * r * r + r + 1.0f;
  return (V)((VI)p + (e << 23));
}

static inline V vsigmoid(V x) {  /* 1 / (1 + exp(-x)); NaN stays NaN */
  V t = -x;
  t = vselect(t < -87.0f, vsplat(-87.0f), t);
  t = vselect(t > 88.0f, vsplat(88.0f), t);
  V r = 1.0f / (vexp(t) + 1.0f);
  return vselect(x != x, x, r);
}
#endif

/* s[r] += sum over k < len of x[r][k * step] times the weight row at w + k * stride, SW
   columns (step 1: row r's inputs are contiguous). */
static inline __attribute__((always_inline)) void accumulate(
    V s[RB][NV], const float *const *x, long len, const long step, const float *w,
    const long stride) {
  for (long k = 0; k < len; ++k, w += stride) {
    V b[NV];
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) b[v] = *(const VU *)(w + v * VL);
#pragma GCC unroll 8
    for (int r = 0; r < RB; ++r) {
      V xk = vsplat(x[r][k * step]);
#pragma GCC unroll 8
      for (int v = 0; v < NV; ++v) s[r][v] += xk * b[v];
    }
  }
}

/* out[r][0:SW] = sigmoid of row r's pre-activation over the SW columns whose weights start
   at w (rows of stride TW): the state part xs[r][0:n], then the constant part xv[r][0:c]. */
static inline __attribute__((always_inline)) void micro(
    const float *const *xs, const float *const *xv, long n, long c, const float *w,
    float *const *out, const int bf16) {
  V s[RB][NV];
#pragma GCC unroll 8
  for (int r = 0; r < RB; ++r)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) s[r][v] = vsplat(0.0f);
  accumulate(s, xs, n, 1, w, TW);
  accumulate(s, xv, c, 1, w + n * TW, TW);
#pragma GCC unroll 8
  for (int r = 0; r < RB; ++r)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) {
      V y = bf16 ? vround_bf16(s[r][v]) : s[r][v];
      y = vsigmoid(y);
      *(VU *)(out[r] + v * VL) = bf16 ? vround_bf16(y) : y;
    }
}

"""

SOURCE = COMMON + r"""
/* One row's inputs: v = u + d where u is given, else d (the row's (H, nu) blocks). */
typedef struct { const float *u, *d, *e; } Row;

static inline float input(Row q, long i) { return q.u ? q.u[i] + q.d[i] : q.d[i]; }

/* x[0:c] = [v_j, v_{j+1} (0 at the last step), (e_j, steps[j],) 1], bfloat16 with bf16. */
static inline void constants(float *x, Row q, const float *steps, long j, long H, long nu,
                             long c, const int bf16) {
  for (long i = 0; i < nu; ++i) {
    x[i] = input(q, j * nu + i);
    x[nu + i] = j + 1 < H ? input(q, (j + 1) * nu + i) : 0.0f;
  }
  if (q.e) {
    for (long i = 0; i < nu; ++i) x[2 * nu + i] = q.e[j * nu + i];
    x[3 * nu] = steps[j];
  }
  x[c - 1] = 1.0f;
  if (bf16)
    for (long i = 0; i < c; ++i) x[i] = round_bf16(x[i]);
}

/* y[0:n] = sigmoid(a0 + (2 v_0) wu), the first state (bfloat16 with bf16); a is scratch of
   n rounded up to VL floats. */
static inline void first_state(float *y, float *a, const float *a0, const float *wu, Row q,
                               long n, long nu, const int bf16) {
  const long nn = (n + VL - 1) / VL * VL;
  for (long i = 0; i < nn; ++i) a[i] = 0.0f;
  for (long k = 0; k < nu; ++k) {
    const float v = 2.0f * input(q, k);
    for (long i = 0; i < n; ++i) a[i] += v * wu[k * n + i];
  }
  for (long i = 0; i < n; ++i) a[i] = a0[i] + a[i];
  for (long i = 0; i < nn; i += VL) {
    V s = vsigmoid(*(const VU *)(a + i));
    *(VU *)(y + i) = bf16 ? vround_bf16(s) : s;
  }
}

/* x[0:m] . w[0:m] (SIMD partial sums, then the tail) */
static inline float dot(const float *x, const float *w, long m) {
  V s = vsplat(0.0f);
  long i = 0;
  for (; i + VL <= m; i += VL) s += *(const VU *)(x + i) * *(const VU *)(w + i);
  float t = 0.0f;
  for (int l = 0; l < VL; ++l) t += s[l];
  for (; i < m; ++i) t += x[i] * w[i];
  return t;
}

static inline __attribute__((always_inline)) int rollout(
    const float *a0, const float *wu, const float *u, const float *d, const float *e,
    const float *steps, const float *wp, const float *w, float *out, long N, long K, long H,
    long n, long nu, long m, long P, const int bf16, int threads) {
  const long c = e ? 3 * nu + 2 : 2 * nu + 1, groups = (N + RB - 1) / RB;
  const long first_cost_tile = n / TW, block = H * nu;
  (void)threads;
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) schedule(static) if (threads > 1)
#endif
  for (long g = 0; g < groups; ++g) {
    float ybuf[2][RB][P], vbuf[RB][c], cs[RB][m];
    const long r0 = g * RB, rb = N - r0 < RB ? N - r0 : RB;
    Row rows[RB];
    float *ys[RB], *yn[RB];
    const float *xs[RB], *xv[RB];
    for (int r = 0; r < RB; ++r) {
      const long row = r0 + (r < rb ? r : rb - 1);  /* a short group repeats its last row */
      rows[r] = (Row){u ? u + row / K * block : 0, d + row * block, e ? e + row * block : 0};
      ys[r] = ybuf[0][r];
      yn[r] = ybuf[1][r];
      xs[r] = ys[r];
      xv[r] = vbuf[r];
      first_state(ys[r], yn[r], a0 + row / K * n, wu, rows[r], n, nu, bf16);
      for (long i = 0; i < m; ++i) cs[r][i] = 0.0f;
    }
    for (long j = 0; j < H; ++j) {
      for (int r = 0; r < RB; ++r) constants(vbuf[r], rows[r], steps, j, H, nu, c, bf16);
      for (long t = j + 1 < H ? 0 : first_cost_tile; t < P / TW; ++t)
        for (long sub = 0; sub < TW; sub += SW) {
          float *o[RB];
          for (int r = 0; r < RB; ++r) o[r] = yn[r] + t * TW + sub;
          micro(xs, xv, n, c, wp + t * (n + c) * TW + sub, o, bf16);
        }
      for (int r = 0; r < RB; ++r) {
        for (long i = 0; i < m; ++i) cs[r][i] += yn[r][n + i];
        float *swap = ys[r];
        xs[r] = ys[r] = yn[r];
        yn[r] = swap;
      }
    }
    for (long r = 0; r < rb; ++r) out[r0 + r] = dot(cs[r], w, m);
  }
  return 0;
}

int octo_kernel(const float *a0, const float *wu, const float *u, const float *d,
                const float *e, const float *steps, const float *wp, const float *w, float *out,
                long N, long K, long H, long n, long nu, long m, long P, int bf16, int threads) {
  if (bf16)
    return rollout(a0, wu, u, d, e, steps, wp, w, out, N, K, H, n, nu, m, P, 1, threads);
  return rollout(a0, wu, u, d, e, steps, wp, w, out, N, K, H, n, nu, m, P, 0, threads);
}
"""

TRAIN_SOURCE = COMMON + r"""
/* The rollout of given (a1, Vc) and its gradient, for training. */
#include <stdlib.h>
#ifdef _OPENMP
#include <omp.h>
#endif

/* out[r][0:SW] = d * (1 - y) * y (the gradient through the sigmoid y[r][0:SW]) of
   d = x[r][0:len] times the len weight rows at w (stride TW); with bf16, d and the result
   rounded to bfloat16 (torch's bfloat16 product and sigmoid_backward). */
static inline __attribute__((always_inline)) void micro_grad(
    const float *const *x, long len, const float *w, const float *const *y,
    float *const *out, const int bf16) {
  V s[RB][NV];
#pragma GCC unroll 8
  for (int r = 0; r < RB; ++r)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) s[r][v] = vsplat(0.0f);
  accumulate(s, x, len, 1, w, TW);
#pragma GCC unroll 8
  for (int r = 0; r < RB; ++r)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) {
      V d = bf16 ? vround_bf16(s[r][v]) : s[r][v];
      V yv = *(const VU *)(y[r] + v * VL);
      V o = d * (1.0f - yv) * yv;
      *(VU *)(out[r] + v * VL) = bf16 ? vround_bf16(o) : o;
    }
}

/* out[r][0:cw] = x[r][0:len] times the len rows of w (cw floats each, cw a multiple of VL):
   a product with few columns, one vector of RB accumulators at a time. */
static inline __attribute__((always_inline)) void micro_narrow(
    const float *const *x, long len, const float *w, long cw, float *const *out) {
  for (long v0 = 0; v0 < cw; v0 += VL) {
    V s[RB];
#pragma GCC unroll 8
    for (int r = 0; r < RB; ++r) s[r] = vsplat(0.0f);
    const float *wk = w + v0;
    for (long k = 0; k < len; ++k, wk += cw) {
      const V b = *(const VU *)wk;
#pragma GCC unroll 8
      for (int r = 0; r < RB; ++r) s[r] += vsplat(x[r][k]) * b;
    }
#pragma GCC unroll 8
    for (int r = 0; r < RB; ++r) *(VU *)(out[r] + v0) = s[r];
  }
}

/* The forward rollout of rows r0 .. r0 + RB - 1 (rows past N repeat row N - 1): s_0 =
   sigmoid(a1) in y0[r], step j's outputs [s_{j+1}, c_j] in y[(j RB + r) P ...] (P floats; the
   last step computes only the tiles holding cost columns) and its constant inputs Vc_j in
   x[(j RB + r) c ...]; all bfloat16-rounded with bf16, as the torch rollout stores them. */
static inline __attribute__((always_inline)) void forward_rows(
    const float *a1, const float *vc, const float *wp, long N, long H, long n, long c,
    long P, long r0, float *y0, float *y, float *x, const int bf16) {
  const long nn = (n + VL - 1) / VL * VL;
  const float *xs[RB], *xv[RB];
  for (int r = 0; r < RB; ++r) {
    const long row = r0 + r < N ? r0 + r : N - 1;
    float *s = y0 + r * P;
    for (long i = 0; i < nn; ++i) s[i] = i < n ? a1[row * n + i] : 0.0f;
    for (long i = 0; i < nn; i += VL) {
      V t = vsigmoid(*(const VU *)(s + i));
      *(VU *)(s + i) = bf16 ? vround_bf16(t) : t;
    }
    xs[r] = s;
  }
  for (long j = 0; j < H; ++j) {
    for (int r = 0; r < RB; ++r) {
      const long row = r0 + r < N ? r0 + r : N - 1;
      const float *src = vc + (j * N + row) * c;
      float *xr = x + (j * RB + r) * c;
      for (long i = 0; i < c; ++i) xr[i] = bf16 ? round_bf16(src[i]) : src[i];
      xv[r] = xr;
    }
    float *yj = y + j * RB * P;
    for (long t = j + 1 < H ? 0 : n / TW; t < P / TW; ++t)
      for (long sub = 0; sub < TW; sub += SW) {
        float *o[RB];
        for (int r = 0; r < RB; ++r) o[r] = yj + r * P + t * TW + sub;
        micro(xs, xv, n, c, wp + t * (n + c) * TW + sub, o, bf16);
      }
    for (int r = 0; r < RB; ++r) xs[r] = yj + r * P;
  }
}

/* With g NULL: acc (N, m) = sum over the steps of the costs c_j. Else the gradient of
   sum(g * acc): ga1 (N, n), gvc (H, N, c) where it is not NULL, and gw[thread] (n + c, P)
   += sum_j X_j^T G_j (one zeroed block per thread; the caller sums them). wp: Waug packed for
   the forward products ((P / TW, n + c, TW)), wt: Waug[:n]^T packed ((Q / TW, n + m, TW)),
   wc: Waug[n:]^T ((n + m, CW), CW = c rounded up to 16). Returns 1 where a buffer cannot be
   allocated. */
int octo_kernel(const float *a1, const float *vc, const float *wp, const float *wt,
                const float *wc, const float *g, float *acc, float *ga1, float *gvc,
                float *gw, long N, long H, long n, long c, long m, long P, long Q, int bf16,
                int threads) {
  const long groups = (N + RB - 1) / RB, HR = H * RB, CW = (c + 15) / 16 * 16;
  const size_t per = (size_t)RB * P + (size_t)HR * P + (size_t)HR * c
                     + (g ? (size_t)HR * P + (size_t)RB * Q + (size_t)(n + c) * HR + RB
                            + (size_t)RB * CW : 0);
  int failed = 0;
  (void)threads;
#ifdef _OPENMP
#pragma omp parallel num_threads(threads) if (threads > 1)
#endif
  {
#ifdef _OPENMP
    const int tid = omp_get_thread_num();
#else
    const int tid = 0;
#endif
    float *buf = calloc(per, sizeof(float));
    if (!buf) {
#ifdef _OPENMP
#pragma omp atomic write
#endif
      failed = 1;
    }
    float *y0 = buf, *y = y0 + RB * P, *x = y + HR * P, *G = x + HR * c, *D = G + HR * P;
    float *XS = D + RB * Q, *GV = XS + (size_t)(n + c) * HR + RB;
    float *gwt = gw ? gw + (size_t)tid * (n + c) * P : 0;
#ifdef _OPENMP
#pragma omp for schedule(static)
#endif
    for (long grp = 0; grp < groups; ++grp) {
      if (!buf) continue;
      const long r0 = grp * RB, rb = N - r0 < RB ? N - r0 : RB;
      if (bf16) forward_rows(a1, vc, wp, N, H, n, c, P, r0, y0, y, x, 1);
      else forward_rows(a1, vc, wp, N, H, n, c, P, r0, y0, y, x, 0);
      if (!g) {  /* each column summed over the steps in order, as torch's acc.add_ */
        for (long r = 0; r < rb; ++r) {
          const float *yr = y + r * P + n;
          float *out = acc + (r0 + r) * m;
          long i = 0;
          for (; i + VL <= m; i += VL) {
            V s = vsplat(0.0f);
            for (long j = 0; j < H; ++j) s += *(const VU *)(yr + j * RB * P + i);
            *(VU *)(out + i) = s;
          }
          for (; i < m; ++i) {
            float s = 0.0f;
            for (long j = 0; j < H; ++j) s += yr[j * RB * P + i];
            out[i] = s;
          }
        }
        continue;
      }
      for (long j = H - 1; j >= 0; --j) {
        const float *gp[RB], *sp[RB];
        float *o[RB];
        for (int r = 0; r < RB; ++r) {
          const long k = j * RB + r, row = r0 + r;
          float *Gr = G + k * P;
          const float *cj = y + k * P + n;
          const float *sj = j ? y + ((j - 1) * RB + r) * P : y0 + r * P;
          const float *xj = x + k * c;
          const float *gr = g + row * m;  /* repeated rows (r >= rb) add nothing */
          long i = 0;
          for (; i + VL <= m; i += VL) {
            V gi = r < rb ? *(const VU *)(gr + i) : vsplat(0.0f), cv = *(const VU *)(cj + i);
            if (bf16) gi = vround_bf16(gi);
            V d = gi * (1.0f - cv) * cv;
            *(VU *)(Gr + n + i) = bf16 ? vround_bf16(d) : d;
          }
          for (; i < m; ++i) {
            float gi = r < rb ? gr[i] : 0.0f;
            if (bf16) gi = round_bf16(gi);
            const float d = gi * (1.0f - cj[i]) * cj[i];
            Gr[n + i] = bf16 ? round_bf16(d) : d;
          }
          if (j + 1 < H) memcpy(Gr, D + r * Q, n * sizeof(float));
          else memset(Gr, 0, n * sizeof(float));
          for (long l = n + m; l < P; ++l) Gr[l] = 0.0f;
          memcpy(XS + k * (n + c), sj, n * sizeof(float));
          memcpy(XS + k * (n + c) + n, xj, c * sizeof(float));
          gp[r] = Gr;
          sp[r] = sj;
        }
        if (gvc) {  /* gVc_j = G_j Waug[n:]^T */
          float *go[RB];
          for (int r = 0; r < RB; ++r) go[r] = GV + r * CW;
          micro_narrow(gp, n + m, wc, CW, go);
          for (long r = 0; r < rb; ++r)
            for (long l = 0; l < c; ++l) {
              const float s = GV[r * CW + l];
              gvc[(j * N + r0 + r) * c + l] = bf16 ? round_bf16(s) : s;
            }
        }
        for (long t = 0; t < Q / TW; ++t)
          for (long sub = 0; sub < TW; sub += SW) {
            const float *ys[RB];
            for (int r = 0; r < RB; ++r) {
              o[r] = D + r * Q + t * TW + sub;
              ys[r] = sp[r] + t * TW + sub;
            }
            if (bf16) micro_grad(gp, n + m, wt + t * (n + m) * TW + sub, ys, o, 1);
            else micro_grad(gp, n + m, wt + t * (n + m) * TW + sub, ys, o, 0);
          }
      }
      for (long r = 0; r < rb; ++r)
        for (long i = 0; i < n; ++i) ga1[(r0 + r) * n + i] = D[r * Q + i];
      for (long i0 = 0; i0 < n + c; i0 += RB) {
        /* the last block overlaps the one before (its rows are stored once) */
        const long i1 = n + c - i0 < RB && n + c >= RB ? n + c - RB : i0;
        for (long sub = 0; sub < P; sub += SW) {
          V s[RB][NV];
#pragma GCC unroll 8
          for (int r = 0; r < RB; ++r)
#pragma GCC unroll 8
            for (int v = 0; v < NV; ++v) s[r][v] = vsplat(0.0f);
          const float *xr[RB];  /* column i1 + r of X over the group's steps */
          for (int r = 0; r < RB; ++r) xr[r] = XS + i1 + r;
          accumulate(s, xr, HR, n + c, G + sub, P);
          for (int r = (int)(i0 - i1); r < RB && i1 + r < n + c; ++r)
#pragma GCC unroll 8
            for (int v = 0; v < NV; ++v) *(VU *)(gwt + (i1 + r) * P + sub + v * VL) += s[r][v];
        }
      }
    }
    free(buf);
  }
  return failed;
}
"""


def _build(name: str, source: str, pointers: int, longs: int, ints: int):
    """The ``octo_kernel`` of ``source`` as a ctypes function (built, or loaded from the cache)
    with OpenMP and else without, or ``None`` where neither builds (a one-line notice)."""
    from octoolbox.lowering import compile as _compile
    from octoolbox.lowering import native

    if not native.available():
        return None
    errors = []
    for openmp in (("-fopenmp",), ()):
        try:
            fn = native._load_kernel(name, source, native.FLAGS + openmp, native._LIBS + openmp)
        except (RuntimeError, OSError) as exc:
            errors.append((str(exc) or repr(exc)).splitlines()[0][:200])
            if isinstance(exc, _compile.CompilerTimeoutError):
                break
            continue
        fn.restype = ctypes.c_int
        fn.argtypes = ([ctypes.c_void_p] * pointers + [ctypes.c_long] * longs
                       + [ctypes.c_int] * ints)
        return fn
    native.notice(f"PI-Net's {name} kernel did not build ({'; '.join(errors)}); "
                  "running the torch rollout")
    return None


@functools.lru_cache(maxsize=1)
def kernel():
    """The compiled planner kernel (a ctypes function; built or loaded from the cache on the
    first call), or ``None`` where it cannot be built: no C compiler, or the compiler rejects
    the source with OpenMP and without (a one-line notice on stderr)."""
    return _build("pinet_rollout", SOURCE, 9, 7, 2)


@functools.lru_cache(maxsize=1)
def train_kernel():
    """The compiled training kernel (:func:`rollout_sums`, :func:`rollout_grads`), or
    ``None`` where it cannot be built, as :func:`kernel`."""
    return _build("pinet_train", TRAIN_SOURCE, 10, 7, 2)


def pack_weights(Waug: torch.Tensor, n: int) -> torch.Tensor:
    """``Waug (n + c, n + m)`` as the kernel reads it: columns padded with zeros to a multiple
    ``P`` of :data:`TILE`, then tile by tile, ``(P / TILE, n + c, TILE)`` contiguous."""
    K, cols = Waug.shape
    P = -(-cols // TILE) * TILE
    padded = torch.nn.functional.pad(Waug, (0, P - cols))
    return padded.view(K, P // TILE, TILE).transpose(0, 1).contiguous()


def path_costs(a0: torch.Tensor, Wu: torch.Tensor, D: torch.Tensor, Waug: torch.Tensor,
               w: torch.Tensor, bf16: bool, U: torch.Tensor | None = None,
               eps: torch.Tensor | None = None,
               steps: torch.Tensor | None = None) -> torch.Tensor:
    """``(B K,)`` float32: the path costs ``rollout_costs(a1, Vc, Waug, dtype) @ w``
    (:func:`octoolbox_learn.policies.pinet.rollout_costs`, ``dtype`` bfloat16 with ``bf16``,
    else float32) with ``a1, Vc =`` :func:`octoolbox_learn.policies.pinet.rollout_inputs`
    ``(a0, Wu, V, eps, steps)`` of ``V = U[:, None] + D`` (``V = D`` without ``U``), from
    float32 CPU tensors ``a0 (B, n)``, ``Wu (nu, n)``, ``D (B, K, H, nu)``, ``Waug (n + c,
    n + m)``, ``w (m,)`` and optional ``U (B, H, nu)``, ``eps (B, K, H, nu)`` with ``steps
    (H,)`` (both or neither; then ``c = 3 nu + 2``, else ``2 nu + 1``); no gradient,
    bfloat16 emulated in float32, on ``torch.get_num_threads()`` threads. Neither ``V``,
    ``a1`` nor ``Vc`` is formed: each row reads its ``(H, nu)`` blocks of ``D``, ``U`` and
    ``eps`` where it is carried through the horizon.

    Raises ``RuntimeError`` where :func:`kernel` is ``None`` (callers check it first),
    ``ValueError`` for ``eps`` without ``steps`` or the reverse, or a ``Waug`` of the wrong
    number of rows."""
    fn = kernel()
    if fn is None:
        raise RuntimeError("PI-Net's rollout kernel is not available on this machine")
    B, K, H, nu = D.shape
    n = a0.shape[1]
    m = Waug.shape[1] - n
    c = 2 * nu + 1 if eps is None else 3 * nu + 2
    if (eps is None) != (steps is None):
        raise ValueError("eps and steps go together (the paper's cost inputs)")
    if Waug.shape[0] != n + c:
        raise ValueError(f"Waug must have n + c = {n + c} rows; got {Waug.shape[0]}")
    W = Waug.detach()
    Wp = pack_weights(W.to(torch.bfloat16).float() if bf16 else W, n)
    args = [None if t is None else t.detach().contiguous() for t in (a0, Wu, U, D, eps, steps)]
    args += [Wp, w.detach().contiguous(), torch.empty(B * K, dtype=torch.float32)]
    fn(*(0 if t is None else t.data_ptr() for t in args), B * K, K, H, n, nu, m,
       Wp.shape[0] * TILE, int(bf16), torch.get_num_threads())
    return args[-1]


def _train_weights(Waug: torch.Tensor, n: int, bf16: bool):
    """``(Wp, Wt, Wc, P, Q)``: ``Waug`` (bfloat16-rounded with ``bf16``) packed for the
    forward products (:func:`pack_weights`), ``Waug[:n]^T`` packed for the state gradient
    (``(Q / TILE, n + m, TILE)``, ``Q`` the state width rounded up to :data:`TILE`) and
    ``Waug[n:]^T`` for the input gradient, its ``c`` columns padded to a multiple of 16."""
    W = Waug.detach().float()
    if bf16:
        W = W.to(torch.bfloat16).float()
    Wp = pack_weights(W, n)
    P = Wp.shape[0] * TILE
    Wt = pack_weights(W[:n].t(), 0)
    c = W.shape[0] - n
    Wc = torch.nn.functional.pad(W[n:].t(), (0, -(-c // 16) * 16 - c)).contiguous()
    return Wp, Wt, Wc, P, Wt.shape[0] * TILE


def _check(a1: torch.Tensor, Vc: torch.Tensor, Waug: torch.Tensor):
    fn = train_kernel()
    if fn is None:
        raise RuntimeError("PI-Net's training kernel is not available on this machine")
    H, N, c = Vc.shape
    n = a1.shape[1]
    if a1.shape[0] != N or Waug.shape[0] != n + c:
        raise ValueError(f"a1 {tuple(a1.shape)}, Vc {tuple(Vc.shape)} and Waug "
                         f"{tuple(Waug.shape)} do not fit (N, n), (H, N, c), (n + c, n + m)")
    return fn, H, N, c, n, Waug.shape[1] - n


def _call(fn, a1, Vc, weights, g, outputs, sizes, bf16, threads) -> None:
    Wp, Wt, Wc, P, Q = weights
    ptrs = [0 if t is None else t.data_ptr() for t in (a1, Vc, Wp, Wt, Wc, g, *outputs)]
    if fn(*ptrs, *sizes, P, Q, int(bf16), threads):
        raise MemoryError("PI-Net's training kernel could not allocate its row buffers")


def rollout_sums(a1: torch.Tensor, Vc: torch.Tensor, Waug: torch.Tensor,
                 bf16: bool) -> torch.Tensor:
    """``(N, m)`` float32: :func:`octoolbox_learn.policies.pinet.rollout_costs` ``(a1, Vc,
    Waug, dtype)`` (``dtype`` bfloat16 with ``bf16``, emulated in float32, else float32) of
    float32 CPU tensors ``a1 (N, n)``, ``Vc (H, N, c)``, ``Waug (n + c, n + m)``, on
    ``torch.get_num_threads()`` threads; nothing is kept (:func:`rollout_grads` computes the
    rollout again).

    Raises ``RuntimeError`` where :func:`train_kernel` is ``None``, ``ValueError`` for shapes
    that do not fit."""
    fn, H, N, c, n, m = _check(a1, Vc, Waug)
    acc = torch.empty(N, m)
    _call(fn, a1.detach().contiguous(), Vc.detach().contiguous(),
          _train_weights(Waug, n, bf16), None, (acc, None, None, None), (N, H, n, c, m), bf16,
          torch.get_num_threads())
    return acc


def rollout_grads(a1: torch.Tensor, Vc: torch.Tensor, Waug: torch.Tensor, grad: torch.Tensor,
                  bf16: bool, input_grad: bool = True):
    """``(ga1, gVc, gW)``: the gradients of ``sum(grad * rollout_sums(a1, Vc, Waug, bf16))``
    with respect to ``a1 (N, n)``, ``Vc (H, N, c)`` (``None`` unless ``input_grad``) and
    ``Waug``, as :class:`octoolbox_learn.policies.pinet._Rollout`'s backward computes them;
    ``grad (N, m)``. Each block of rows is rolled out again, its activations kept in buffers
    of a few hundred kB, and carried back through the horizon at once; the weight gradient
    is summed over a block's steps and rows in one product per block. In float32 the results
    equal the torch backward's to float32 rounding; with ``bf16`` the activations, ``grad``
    and the pre-activation gradients are rounded to bfloat16 where the torch bfloat16
    backward stores them, and the weight gradient is summed in float32.

    Raises as :func:`rollout_sums`."""
    fn, H, N, c, n, m = _check(a1, Vc, Waug)
    weights = _train_weights(Waug, n, bf16)
    threads = torch.get_num_threads()
    ga1 = torch.empty(N, n)
    gVc = torch.empty(H, N, c) if input_grad else None
    gW = torch.zeros(threads, n + c, weights[3])
    _call(fn, a1.detach().contiguous(), Vc.detach().contiguous(), weights,
          grad.detach().float().contiguous(), (None, ga1, gVc, gW), (N, H, n, c, m), bf16,
          threads)  # the threads gW has a block for
    return ga1, gVc, gW.sum(0)[:, :n + m]
