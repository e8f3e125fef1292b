/* mfal.greedy._box_qp_2d in C: argmin u^T H u + g^T u + c over a 2-D box, per row.
 *
 * The same 9 clipped candidates (4 corners, 4 edge stationary points, the interior
 * one), the same operations in the same order, each rounded once (built with
 * -ffp-contract=off and no reassociation), NaN values never selected, the first of
 * equal minima taken, NaN rows where a coefficient is not finite: the numpy
 * function's results bit for bit, in a tenth of its time (numpy's per-call overhead
 * on a few hundred rows dominates it there).  H (P, 2, 2), g (P, 2), c (P,) and
 * u (P, 2), q (P,) are C-contiguous.
 */
#include <math.h>

#if defined(_WIN32)
#define MFAL_EXPORT __declspec(dllexport)
#else
#define MFAL_EXPORT __attribute__((visibility("default")))
#endif

/* np.clip: NaN stays NaN; ties keep v, as numpy's maximum and minimum do */
static double clip(double v, double lo, double hi) {
  v = v < lo ? lo : v;
  return v > hi ? hi : v;
}

MFAL_EXPORT void mfal_box_qp_2d(const double* H, const double* g, const double* c,
                                const double* lower, const double* upper, long P, double* u,
                                double* q) {
  const double l0 = lower[0], l1 = lower[1], h0 = upper[0], h1 = upper[1];
  for (long p = 0; p < P; ++p) {
    const double a = H[4 * p], d = H[4 * p + 3];
    const double b = 0.5 * (H[4 * p + 1] + H[4 * p + 2]);
    const double g0 = g[2 * p], g1 = g[2 * p + 1], cc = c[p];
    const double half_a = 0.5 / (a != 0.0 ? a : 1.0), half_d = 0.5 / (d != 0.0 ? d : 1.0);
    const double two_b = 2.0 * b;
    const double det = a * d - b * b;
    const double r = 0.5 / (det != 0.0 ? det : 1.0);
    double U0[9] = {l0, l0, h0, h0, -(g0 + two_b * l1) * half_a, -(g0 + two_b * h1) * half_a,
                    l0, h0, (b * g1 - d * g0) * r};
    double U1[9] = {l1, h1, l1, h1, l1, h1, -(g1 + two_b * l0) * half_d,
                    -(g1 + two_b * h0) * half_d, (b * g0 - a * g1) * r};
    int best = 0;
    double best_q = INFINITY;
    for (int k = 0; k < 9; ++k) {
      const double x = clip(U0[k], l0, h0), y = clip(U1[k], l1, h1);
      U0[k] = x;
      U1[k] = y;
      double Q = a * x;
      Q += two_b * y;
      Q += g0;
      Q *= x;
      double Q1 = d * y;
      Q1 += g1;
      Q1 *= y;
      Q += Q1;
      Q += cc;
      if (isnan(Q)) Q = INFINITY;
      if (k == 0 || Q < best_q) { best = k; best_q = Q; }
    }
    if (!(isfinite(H[4 * p]) && isfinite(H[4 * p + 1]) && isfinite(H[4 * p + 2]) &&
          isfinite(H[4 * p + 3]) && isfinite(g0) && isfinite(g1) && isfinite(cc))) {
      u[2 * p] = u[2 * p + 1] = q[p] = NAN;
    } else {
      u[2 * p] = U0[best];
      u[2 * p + 1] = U1[best];
      q[p] = best_q;
    }
  }
}
