"""PI-Net's gradient-free planner rollout as one compiled C kernel (the fast path).

:func:`rollout_costs` computes exactly what :func:`octoolbox_learn.policies.pinet.rollout_costs`
computes (the sum over the horizon of the cost layer's sigmoids, see
:class:`octoolbox_learn.policies.pinet._Rollout`), but fuses each step: groups of a few rows
are carried through all ``H`` steps at once, their state held in buffers of a few kB that
stay in the L1 cache, and each step's product ``X_j Waug`` is computed by a register-tiled
SIMD micro-kernel whose accumulators go through the sigmoid (a polynomial ``exp`` and, with
AVX-512, a refined reciprocal estimate) straight into the next step's input. Nothing of size
``N`` is written but the result, and there is no per-step call overhead.

Precision: products are float32 fused multiply-adds in another order than the BLAS's, and
the sigmoid is within a few float32 ulps of torch's, so results equal the torch path's to
float32 rounding. With ``bf16`` the kernel emulates the torch path's bfloat16 rollout in
float32 arithmetic: the weights, the inputs ``[v_j, v_{j+1}, 1]``, every pre-activation and
every stored activation are rounded to bfloat16 (round to nearest even) where the torch path
stores them in bfloat16, the products of bfloat16 values are exact in float32 and the sums
are float32, as a bfloat16 GEMM's are. A pre-activation within a float32 rounding of a
bfloat16 tie may round the other way, so bfloat16 results differ from the torch path's within
bfloat16 precision. This is the fast path for bfloat16 only where the CPU lacks native
bfloat16 products (there the torch path is emulated and slow).

The kernel is built with :func:`octoolbox.lowering.compile.source_library` (the toolbox's
compiler lookup and on-disk cache) through the loader of :mod:`octoolbox.lowering.native`,
with its flags (``-O3 -march=native``, no fast-math), with OpenMP where the compiler has
it, on first use; :func:`kernel` is ``None`` where it cannot be built (no compiler, a failed
build: a one-line notice on stderr), and the caller then runs the torch path.
"""

from __future__ import annotations

import ctypes
import functools

import torch

TILE = 64  # columns of one packed weight tile (the C source's TW)

SOURCE = r"""/* PI-Net's gradient-free rollout: octoolbox_learn.policies.pinet_kernel */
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
static inline V vselect(VI m, V a, V b) { return (V)((m & (VI)a) | (~m & (VI)b)); }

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
  V d = vexp(t) + 1.0f;
#if defined(__AVX512F__)
  V r = (V)_mm512_rcp14_ps((__m512)d);
  r = r * (2.0f - d * r);  /* one Newton step: relative error 2^-28 */
#else
  V r = 1.0f / d;
#endif
  return vselect(x != x, x, r);
}

/* s[r] += x[r][0:len] times the len weight rows at w (stride TW), SW columns. */
static inline __attribute__((always_inline)) void accumulate(
    V s[RB][NV], const float *const *x, long len, const float *w) {
  for (long k = 0; k < len; ++k, w += TW) {
    V b[NV];
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) b[v] = *(const VU *)(w + v * VL);
#pragma GCC unroll 8
    for (int r = 0; r < RB; ++r) {
      V xk = vsplat(x[r][k]);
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
  accumulate(s, xs, n, w);
  accumulate(s, xv, c, w + n * TW);
#pragma GCC unroll 8
  for (int r = 0; r < RB; ++r)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) {
      V y = bf16 ? vround_bf16(s[r][v]) : s[r][v];
      y = vsigmoid(y);
      *(VU *)(out[r] + v * VL) = bf16 ? vround_bf16(y) : y;
    }
}

static inline __attribute__((always_inline)) int rollout(
    const float *a1, const float *vc, const float *wp, float *acc, long N, long H, long n,
    long c, long m, long P, const int bf16, int threads) {
  const long K = n + c, groups = (N + RB - 1) / RB, first_cost_tile = n / TW;
  (void)threads;
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) schedule(static) if (threads > 1)
#endif
  for (long g = 0; g < groups; ++g) {
    float ybuf[2][RB][P], vbuf[RB][c], cs[RB][m];
    const long r0 = g * RB, rb = N - r0 < RB ? N - r0 : RB;
    long rows[RB];
    float *ys[RB], *yn[RB];
    const float *xs[RB], *xv[RB];
    for (int r = 0; r < RB; ++r) {
      rows[r] = r0 + (r < rb ? r : rb - 1);  /* a short group repeats its last row */
      ys[r] = ybuf[0][r];
      yn[r] = ybuf[1][r];
      for (long i = 0; i < n; ++i) {
        float y = 1.0f / (1.0f + expf(-a1[rows[r] * n + i]));
        ys[r][i] = bf16 ? round_bf16(y) : y;
      }
      for (long i = 0; i < m; ++i) cs[r][i] = 0.0f;
    }
    for (long j = 0; j < H; ++j) {
      for (int r = 0; r < RB; ++r) {
        const float *v = vc + (j * N + rows[r]) * c;
        if (bf16) {
          for (long i = 0; i < c; ++i) vbuf[r][i] = round_bf16(v[i]);
          v = vbuf[r];
        }
        xs[r] = ys[r];
        xv[r] = v;
      }
      for (long t = j + 1 < H ? 0 : first_cost_tile; t < P / TW; ++t)
        for (long sub = 0; sub < TW; sub += SW) {
          float *o[RB];
          for (int r = 0; r < RB; ++r) o[r] = yn[r] + t * TW + sub;
          micro(xs, xv, n, c, wp + t * K * TW + sub, o, bf16);
        }
      for (int r = 0; r < RB; ++r) {
        for (long i = 0; i < m; ++i) cs[r][i] += yn[r][n + i];
        float *swap = ys[r];
        ys[r] = yn[r];
        yn[r] = swap;
      }
    }
    for (long r = 0; r < rb; ++r) memcpy(acc + (r0 + r) * m, cs[r], m * sizeof(float));
  }
  return 0;
}

int octo_kernel(const float *a1, const float *vc, const float *wp, float *acc, long N,
                long H, long n, long c, long m, long P, int bf16, int threads) {
  if (bf16) return rollout(a1, vc, wp, acc, N, H, n, c, m, P, 1, threads);
  return rollout(a1, vc, wp, acc, N, H, n, c, m, P, 0, threads);
}
"""


@functools.lru_cache(maxsize=1)
def kernel():
    """The compiled kernel (a ctypes function; built or loaded from the cache on the first
    call), or ``None`` where it cannot be built: no C compiler, or the compiler rejects the
    source with OpenMP and without (a one-line notice on stderr)."""
    from octoolbox.lowering import compile as _compile
    from octoolbox.lowering import native

    if not native.available():
        return None
    errors = []
    for openmp in (("-fopenmp",), ()):
        try:
            fn = native._load_kernel("pinet_rollout", SOURCE, native.FLAGS + openmp,
                                     native._LIBS + openmp)
        except (RuntimeError, OSError) as exc:
            errors.append((str(exc) or repr(exc)).splitlines()[0][:200])
            if isinstance(exc, _compile.CompilerTimeoutError):
                break
            continue
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_long] * 6 + [ctypes.c_int] * 2
        return fn
    native.notice(f"PI-Net's rollout kernel did not build ({'; '.join(errors)}); "
                  "running the torch rollout")
    return None


def pack_weights(Waug: torch.Tensor, n: int) -> torch.Tensor:
    """``Waug (n + c, n + m)`` as the kernel reads it: columns padded with zeros to a multiple
    ``P`` of :data:`TILE`, then tile by tile, ``(P / TILE, n + c, TILE)`` contiguous."""
    K, cols = Waug.shape
    P = -(-cols // TILE) * TILE
    padded = torch.nn.functional.pad(Waug, (0, P - cols))
    return padded.view(K, P // TILE, TILE).transpose(0, 1).contiguous()


def rollout_costs(a1: torch.Tensor, Vc: torch.Tensor, Waug: torch.Tensor,
                  bf16: bool) -> torch.Tensor:
    """``(N, m)`` float32: the kernel's :func:`octoolbox_learn.policies.pinet.rollout_costs`
    of float32 CPU tensors ``a1 (N, n)``, ``Vc (H, N, c)``, ``Waug (n + c, n + m)`` (no
    gradient), in bfloat16 emulation with ``bf16``; on ``torch.get_num_threads()`` threads.

    Raises ``RuntimeError`` where :func:`kernel` is ``None`` (callers check it first)."""
    fn = kernel()
    if fn is None:
        raise RuntimeError("PI-Net's rollout kernel is not available on this machine")
    H, N, c = Vc.shape
    n = a1.shape[1]
    m = Waug.shape[1] - n
    W = Waug.detach()
    Wp = pack_weights(W.to(torch.bfloat16).float() if bf16 else W, n)
    a1c, Vcc = a1.detach().contiguous(), Vc.detach().contiguous()
    acc = torch.empty(N, m, dtype=torch.float32)
    fn(a1c.data_ptr(), Vcc.data_ptr(), Wp.data_ptr(), acc.data_ptr(), N, H, n, c, m,
       Wp.shape[0] * TILE, int(bf16), torch.get_num_threads())
    return acc
