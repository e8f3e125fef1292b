/* The ILQG iteration loop of ocp/ilqg_loop.py (run_loop), in C.
 *
 * Appended to the CasADi-generated code of the passes (same translation unit), so
 * it calls ilqg_backward and ilqg_forward directly: no Python, no FunctionBuffer
 * per call.  The logic, its order of floating-point operations included, is that
 * of run_loop line by line, so both loops produce the same iterates (tested); see
 * ocp/ilqg.py for the line search and the Levenberg-Marquardt schedule.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Python rounds a * b + c twice, in the order written: gcc must neither fuse it (FMA)
 * under -march=native nor reassociate or take reciprocals as the passes above may */
#pragma GCC optimize("fp-contract=off", "no-associative-math", "no-reciprocal-math", \
                     "signed-zeros", "trapping-math", "math-errno")

enum { ILQG_CONVERGED = 1, ILQG_MAX_ITERATIONS = 2, ILQG_NON_FINITE = 3,
       ILQG_MU_MAX_PD = 4, ILQG_MU_MAX_SEARCH = 5, ILQG_EVAL_FAILED = 6, ILQG_NO_MEMORY = 7 };

/* options, in this order */
enum { O_MU_INIT, O_MU_MIN, O_MU_MAX, O_MU_FACTOR, O_MU_POWER, O_ACCEPT_RATIO,
       O_FULL_STEP_RATIO, O_TOL, O_MAX_ITERATIONS, O_PICK_BEST, O_N };

/* one log row: iteration, cost, expected, actual, mu, alpha, accepted, n_fail */
#define LOG_COLS 8

typedef struct {
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real* w;
} ilqg_work;

static void ilqg_log(double* log, int capacity, int* n, double it, double cost, double expected,
                     double actual, double mu, double alpha, double accepted, double n_fail) {
  if (*n < capacity) {
    double* row = log + (size_t)(*n) * LOG_COLS;
    row[0] = it; row[1] = cost; row[2] = expected; row[3] = actual;
    row[4] = mu; row[5] = alpha; row[6] = accepted; row[7] = n_fail;
  }
  (*n)++;  /* counted even when the log is full: the caller sees the truncation */
}

/* The backward pass of ilqg_backward (same outputs: K, k, status), without its MX
   wrapper's copies: the terminal and node functions read and write the arrays in place,
   t = N-1 .. 0, the value's gradient and Hessian alternating between two buffers V
   (2 (nx + nx^2) doubles).  The wrapper's reversals, slices and repmats cost 1.7 of its
   8 us on MACCEPA.  status = (dV1, dV2, n_fail, 0 or NaN if a gain is not finite). */
static int ilqg_sweep_run(const double* X, const double* U, const double* k_prev,
                          const double* w, const double* mu, double* K, double* k,
                          double* status, ilqg_work* wk, double* V) {
  const casadi_int nx = ilqg_backward_node_sparsity_in(0)[0];
  const casadi_int nu = ilqg_backward_node_sparsity_in(3)[0];
  const casadi_int N = ilqg_backward_sparsity_in(1)[1];
  double* Vx[2] = {V, V + nx + nx * nx};
  double* Vxx[2] = {V + nx, V + 2 * nx + nx * nx};
  double dV[2], fail, dv1 = 0.0, dv2 = 0.0, n_fail = 0.0, finite = 0.0;
  int cur = 0;
  wk->arg[0] = X + N * nx; wk->arg[1] = w;
  wk->res[0] = Vx[0]; wk->res[1] = Vxx[0];
  if (ilqg_terminal(wk->arg, wk->res, wk->iw, wk->w, 0)) return 1;
  for (casadi_int t = N - 1; t >= 0; --t) {
    wk->arg[0] = Vx[cur]; wk->arg[1] = Vxx[cur]; wk->arg[2] = X + t * nx;
    wk->arg[3] = U + t * nu; wk->arg[4] = k_prev + t * nu; wk->arg[5] = w; wk->arg[6] = mu;
    wk->res[0] = Vx[1 - cur]; wk->res[1] = Vxx[1 - cur]; wk->res[2] = K + t * nu * nx;
    wk->res[3] = k + t * nu; wk->res[4] = dV; wk->res[5] = &fail;
    if (ilqg_backward_node(wk->arg, wk->res, wk->iw, wk->w, 0)) return 1;
    dv1 += dV[0]; dv2 += dV[1]; n_fail += fail;
    cur = 1 - cur;
  }
  for (casadi_int i = 0; i < N * nu * nx; ++i) finite += K[i] - K[i];
  for (casadi_int i = 0; i < N * nu; ++i) finite += k[i] - k[i];
  status[0] = dv1; status[1] = dv2; status[2] = n_fail; status[3] = finite;
  return 0;
}

/* work arrays for the functions the loop and the sweep call (the largest of their needs;
   not the MX ilqg_backward, which neither calls); 0 when out of memory */
static int ilqg_work_alloc(ilqg_work* wk) {
  casadi_int sz[3][4];
  ilqg_backward_node_work(&sz[0][0], &sz[0][1], &sz[0][2], &sz[0][3]);
  ilqg_terminal_work(&sz[1][0], &sz[1][1], &sz[1][2], &sz[1][3]);
  ilqg_forward_work(&sz[2][0], &sz[2][1], &sz[2][2], &sz[2][3]);
  casadi_int m[4] = {0, 0, 0, 0};
  for (int f = 0; f < 3; ++f)
    for (int j = 0; j < 4; ++j) m[j] = sz[f][j] > m[j] ? sz[f][j] : m[j];
  wk->arg = (const casadi_real**)malloc(sizeof(casadi_real*) * (size_t)(m[0] + 1));
  wk->res = (casadi_real**)malloc(sizeof(casadi_real*) * (size_t)(m[1] + 1));
  wk->iw = (casadi_int*)malloc(sizeof(casadi_int) * (size_t)(m[2] + 1));
  wk->w = (casadi_real*)malloc(sizeof(casadi_real) * (size_t)(m[3] + 1));
  if (!wk->arg || !wk->res || !wk->iw || !wk->w) {
    free(wk->arg); free(wk->res); free(wk->iw); free(wk->w);
    return 0;
  }
  return 1;
}

static void ilqg_work_free(ilqg_work* wk) {
  free(wk->arg); free(wk->res); free(wk->iw); free(wk->w);
}

static double* ilqg_value_buffer(void) {
  const casadi_int nx = ilqg_backward_node_sparsity_in(0)[0];
  return (double*)malloc(sizeof(double) * (size_t)(2 * (nx + nx * nx)));
}

/* ilqg_sweep_run for the Python loop: p = X, U, k_prev, w, mu, K, k, status.
   Returns 0, 1 if a pass failed, ILQG_NO_MEMORY. */
CASADI_SYMBOL_EXPORT int ilqg_sweep(double** p) {
  ilqg_work wk;
  if (!ilqg_work_alloc(&wk)) return ILQG_NO_MEMORY;
  double* V = ilqg_value_buffer();
  if (!V) { ilqg_work_free(&wk); return ILQG_NO_MEMORY; }
  int flag = ilqg_sweep_run(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], &wk, V);
  free(V);
  ilqg_work_free(&wk);
  return flag;
}

/* nominal := candidate slot */
static void ilqg_accept(double* X, double* U, double* xi, double* cost, const double* Xs,
                        const double* Us, const double* xis, const double* costs,
                        casadi_int nX, casadi_int nU, casadi_int nw) {
  memcpy(X, Xs, sizeof(double) * nX);
  memcpy(U, Us, sizeof(double) * nU);
  memcpy(xi, xis, sizeof(double) * nw);
  cost[0] = costs[0];
}

/* p: x0, w, X, U, xi, cost, K, k, k_prev, status, the two candidate slots (X, U, xi,
   cost each), options (O_N), step lengths; n: sizes of X, U, xi and the step lengths;
   counts: log entries written (or wanted, when over capacity) and iterations */
CASADI_SYMBOL_EXPORT int ilqg_run(double** p, const long long* n, double* log, int log_capacity,
                                  int* counts) {
  const double *x0 = p[0], *w = p[1];
  double *X = p[2], *U = p[3], *xi = p[4], *cost = p[5], *K = p[6], *k = p[7];
  double *k_prev = p[8], *status = p[9];
  double *X0s = p[10], *U0s = p[11], *xi0s = p[12], *cost0s = p[13];
  double *X1s = p[14], *U1s = p[15], *xi1s = p[16], *cost1s = p[17];
  const double *opt = p[18], *alphas = p[19];
  const long long nX = n[0], nU = n[1], nw = n[2];
  const int n_alphas = (int)n[3];
  int* n_log = counts;
  ilqg_work wk;
  if (!ilqg_work_alloc(&wk)) return ILQG_NO_MEMORY;
  double* V = ilqg_value_buffer();
  if (!V) { ilqg_work_free(&wk); return ILQG_NO_MEMORY; }
  int mem_f = ilqg_forward_checkout();
  double mu = opt[O_MU_INIT], delta = 1.0, f = opt[O_MU_FACTOR], mu_buf = 0.0, alpha_buf = 0.0;
  const double mu_min = opt[O_MU_MIN], mu_max = opt[O_MU_MAX], tol = opt[O_TOL];
  const double full_ratio = opt[O_FULL_STEP_RATIO], ratio = opt[O_ACCEPT_RATIO];
  const double power = opt[O_MU_POWER];
  const int max_it = (int)opt[O_MAX_ITERATIONS], pick_best = opt[O_PICK_BEST] != 0.0;
  /* the full step alone first; the line search tries the others (all if there are none) */
  const double a_full = alphas[0];
  const double* searched = n_alphas > 1 ? alphas + 1 : alphas;
  const int n_searched = n_alphas > 1 ? n_alphas - 1 : n_alphas;
  double* slot_X[2] = {X0s, X1s};
  double* slot_U[2] = {U0s, U1s};
  double* slot_xi[2] = {xi0s, xi1s};
  double* slot_cost[2] = {cost0s, cost1s};
  int it = 0, reason = 0;
  memset(k_prev, 0, sizeof(double) * nU);
  double c0 = cost[0];

#define BACKWARD() ilqg_sweep_run(X, U, k_prev, w, &mu_buf, K, k, status, &wk, V)
#define FORWARD(s)                                                                  \
  (wk.arg[0] = x0, wk.arg[1] = X, wk.arg[2] = U, wk.arg[3] = K, wk.arg[4] = k,       \
   wk.arg[5] = &alpha_buf, wk.arg[6] = w, wk.res[0] = slot_X[s], wk.res[1] = slot_U[s], \
   wk.res[2] = slot_xi[s], wk.res[3] = slot_cost[s],                                 \
   ilqg_forward(wk.arg, wk.res, wk.iw, wk.w, mem_f))

  for (;;) {
    mu_buf = mu;
    if (BACKWARD()) { reason = ILQG_EVAL_FAILED; break; }
    const double dV1 = status[0], dV2 = status[1], n_fail = status[2], finite = status[3];
    if (!isfinite(finite + dV1 + dV2)) { reason = ILQG_NON_FINITE; break; }
    if (n_fail != 0.0) {
      delta = fmax(delta * f, f);
      mu = fmax(mu * delta, mu_min);
      ilqg_log(log, log_capacity, n_log, it, c0, NAN, NAN, mu, 0.0, 0.0, n_fail);
      if (mu > mu_max) { reason = ILQG_MU_MAX_PD; break; }
      continue;
    }
    if (-(dV1 + dV2) < tol * fmax(1.0, fabs(c0))) {
      /* the computed step is taken unless it raises the cost (see run_loop) */
      if (-(dV1 + dV2) > 0) {
        alpha_buf = a_full;
        if (FORWARD(0)) { reason = ILQG_EVAL_FAILED; break; }
        if (cost0s[0] <= c0) {
          ilqg_accept(X, U, xi, cost, X0s, U0s, xi0s, cost0s, nX, nU, nw);
          memcpy(k_prev, k, sizeof(double) * nU);
        }
      }
      reason = ILQG_CONVERGED;
      break;
    }
    if (it >= max_it) { reason = ILQG_MAX_ITERATIONS; break; }
    it += 1;
    double alpha = a_full;
    alpha_buf = alpha;
    if (FORWARD(0)) { reason = ILQG_EVAL_FAILED; break; }
    double cn = cost0s[0];
    double expected = -(alpha * dV1 + alpha * alpha * dV2), actual = c0 - cn;
    int accepted = isfinite(cn) && expected > 0 && actual >= full_ratio * expected;
    int slot = 0;
    if (!accepted) {
      /* scan the shorter steps, longest first; stop once the decrease falls below the
         best acceptable one so far */
      int have = 0, c_slot = 0, free_slot = 1, failed = 0;
      double best = -INFINITY, c_a = 0, c_e = 0, c_d = 0, c_c = 0;
      double a = 0, e = 0, d = 0, c = 0;
      if (isfinite(cn) && expected > 0 && actual >= ratio * expected) {
        have = 1; c_slot = 0; c_a = alpha; c_e = expected; c_d = actual; c_c = cn; best = actual;
      }
      for (int i = 0; i < n_searched; ++i) {
        a = searched[i];
        alpha_buf = a;
        if (FORWARD(free_slot)) { failed = 1; break; }
        c = slot_cost[free_slot][0];
        e = -(a * dV1 + a * a * dV2);
        d = c0 - c;
        if (!(d > best)) {  /* strict: the first of equal decreases */
          if (have) break;
          continue;
        }
        if (isfinite(c) && e > 0 && d >= ratio * e) {
          have = 1; c_slot = free_slot; c_a = a; c_e = e; c_d = d; c_c = c; best = d;
          free_slot = 1 - free_slot;
          if (!pick_best) break;
        }
      }
      if (failed) { reason = ILQG_EVAL_FAILED; break; }
      accepted = have;
      if (!accepted) { c_slot = free_slot; c_a = a; c_e = e; c_d = d; c_c = c; }
      slot = c_slot; alpha = c_a; expected = c_e; actual = c_d; cn = c_c;
    }
    ilqg_log(log, log_capacity, n_log, it, accepted ? cn : c0, expected, actual, mu, alpha,
             accepted, 0.0);
    if (accepted) {
      ilqg_accept(X, U, xi, cost, slot_X[slot], slot_U[slot], slot_xi[slot], slot_cost[slot],
                  nX, nU, nw);
      c0 = cn;
      memcpy(k_prev, k, sizeof(double) * nU);  /* warm start of the box-QP */
      if (alpha >= a_full) {
        delta = fmin(delta / f, 1 / f);
        mu = mu > 0 ? fmax(mu * delta, mu_min) : 0.0;
      } else {  /* a short step: the quadratic model overreaches */
        mu = fmax(mu, mu_min) / pow(alpha, power);
      }
    } else {
      delta = fmax(delta * f, f);
      mu = fmax(mu * delta, mu_min);
      if (mu > mu_max) { reason = ILQG_MU_MAX_SEARCH; break; }
    }
  }
#undef BACKWARD
#undef FORWARD
  ilqg_forward_release(mem_f);
  free(V);
  ilqg_work_free(&wk);
  counts[1] = it;
  return reason;
}
