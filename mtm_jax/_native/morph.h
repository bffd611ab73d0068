// The exact MTM solver for one problem (one dimension of one query), start to finish in cache.
//
// The same method as the pure-JAX solver (mtm_jax/solvers/exact.py, mtm_jax/_face.py), written
// for one problem at a time instead of for (T, N) columns: the offset problem, the closed form,
// the primal-dual active set on spline face solves (face.h), the Mehrotra interior point as the
// fallback (interior.h), the KKT certificate with the same relative tolerances, and the
// answer's x, J, KKT residual and bound violation. Nothing here knows about Python or XLA.
//
// Problem (paper eq. 2), in offset form x = base + delta, base = demo + ramp:
//     minimize ||D2 delta||^2  s.t.  lo <= delta <= hi,  lo = lower - base, hi = upper - base,
//     delta_0 = delta_{T-1} = 0.
//
// Passes over the samples of one problem: Prepare (the inputs' checks, the offset problem and
// the closed form's violations, fused: the closed form is the first face), one per face solve
// (face.h) and one more over the gaps with violations, and three in Finish (x and its
// violation; J and D2 (x - base); the KKT residual).
#ifndef MTM_JAX_NATIVE_MORPH_H_
#define MTM_JAX_NATIVE_MORPH_H_

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "face.h"
#include "interior.h"
#include "options.h"
#include "simd.h"
#include "workspace.h"

namespace mtm {

struct Prepared {
  int32_t status;  // kSuccess, or why the inputs are invalid
  bool active;     // the closed form (delta = 0) violates a bound
  bool fixed;      // some interior sample is fixed (lower == upper)
  double worst;    // the closed form's largest violation
  double scale;    // the problem's size: demo range, endpoint offset, bounds' offsets
};

// The inputs' checks and the offset problem (mtm_jax._problem.offset_problem): base = demo +
// ramp, the ends exactly the start and goal; lo/hi = bounds - base (0 at the ends); the closed
// form's violations max(lo, -hi) in ws.viol; the fixed samples pinned (ws.fixed, ws.pinned,
// ws.v). The inputs are in ws.demo, ws.lower, ws.upper, padded (Workspace::Pad).
template <int W>
inline Prepared Prepare(Workspace& ws, int64_t n, double start, double goal, const Options& opt) {
  using P = simd::Pack<W>;
  using V = typename P::V;
  using M = typename P::M;
  const int64_t np = Padded(n);
  const double* demo = ws.demo;
  const double* lower = ws.lower;
  const double* upper = ws.upper;
  const double off0 = start - demo[0], off1 = goal - demo[n - 1];
  ws.Ramp(n);
  const double* ramp = ws.ramp;
  const V inf = P::Splat(kInf), zero = P::Splat(0.0), off0_v = P::Splat(off0),
          ramp_v = P::Splat(off1 - off0),
          one = P::Splat(1.0), last_inner = P::Splat(static_cast<double>(n - 2)),
          last = P::Splat(static_cast<double>(n - 1)), start_v = P::Splat(start),
          goal_v = P::Splat(goal);
  V probe_v = zero, mag_v = P::Splat(std::max(std::fabs(start), std::fabs(goal))),
    dmin_v = inf, dmax_v = -inf, bound_v = zero, worst_v = -inf;
  M bad_m = P::False(), fixed_m = P::False();
  // One vector of samples t .. t + W - 1; edge: it may hold an end or padding (lanes past n - 1),
  // whose lo and hi are 0 (the inner vectors skip those selects).
  auto step = [&](int64_t t, bool edge) {
    const V d = P::Load(demo + t), l = P::Load(lower + t), u = P::Load(upper + t);
    probe_v += d - d;  // NaN once a value is not finite
    bad_m |= ~(l <= u) | (l == inf) | (u == -inf);  // a NaN bound, or no room (sorted below)
    const V al = P::Abs(l), au = P::Abs(u);
    mag_v = P::Max(mag_v, P::Max(P::Abs(d), P::Max(P::Select(al < inf, al, zero),
                                                   P::Select(au < inf, au, zero))));
    dmin_v = P::Min(dmin_v, d);
    dmax_v = P::Max(dmax_v, d);
    V b = d + off0_v + P::Load(ramp + t) * ramp_v, lt = l - b, ht = u - b;
    M inside;
    if (edge) {
      const V tv = P::Iota(static_cast<double>(t));
      inside = (tv >= one) & (tv <= last_inner);
      b = P::Select(tv == zero, start_v, P::Select(tv == last, goal_v, b));
      lt = P::Select(inside, l - b, zero);
      ht = P::Select(inside, u - b, zero);
    }
    const V viol = P::Max(lt, -ht);  // the closed form's (delta = 0); 0 at the ends
    worst_v = P::Max(worst_v, viol);
    const V alt = P::Abs(lt), aht = P::Abs(ht);
    bound_v = P::Max(bound_v, P::Max(P::Select(alt < inf, alt, zero),
                                     P::Select(aht < inf, aht, zero)));
    fixed_m |= edge ? inside & (lt == ht) : lt == ht;
    P::Store(ws.base + t, b);
    P::Store(ws.lo + t, lt);
    P::Store(ws.hi + t, ht);
    P::Store(ws.viol + t, viol);
  };
  step(0, true);
  int64_t t = W;
  for (; t + W <= n - 1; t += W) step(t, false);  // every lane an interior sample
  for (; t < np; t += W) step(t, true);
  Prepared p;
  p.status = kSuccess;
  const double probe = (start - start) + (goal - goal) + P::HSum(probe_v);
  if (probe != 0.0 || P::Any(bad_m)) {  // which: a non-finite value first, then no room
    p.status = probe != 0.0 ? kNonFinite : kInfeasible;
    for (int64_t t = 0; t < n; ++t)
      if (lower[t] != lower[t] || upper[t] != upper[t]) p.status = kNonFinite;
  } else if (start < lower[0] || start > upper[0] || goal < lower[n - 1] ||
             goal > upper[n - 1]) {
    p.status = kInfeasible;
  } else {
    const double magnitude = P::HMax(mag_v);
    if (magnitude > opt.max_magnitude || (magnitude > 0.0 && magnitude < opt.min_magnitude))
      p.status = kOutOfRange;
  }
  p.worst = P::HMax(worst_v);
  p.active = p.worst > 0.0;
  p.fixed = P::Any(fixed_m);
  p.scale = std::max(std::max(P::HMax(dmax_v) - P::HMin(dmin_v), std::fabs(goal - start)),
                     P::HMax(bound_v));
  if (!(p.scale > 0.0)) p.scale = 1.0;
  // The pins: the ends, and the fixed samples (lower == upper: rare) at their values. (v is read
  // only where pinned.)
  for (uint8_t* a : {ws.fixed, ws.pinned, ws.at_lo, ws.at_hi}) std::memset(a, 0, np);
  ws.fixed[0] = ws.pinned[0] = ws.fixed[n - 1] = ws.pinned[n - 1] = 1;
  ws.v[0] = ws.v[n - 1] = 0.0;
  if (p.fixed) {
    for (int64_t t = 1; t < n - 1; ++t) {
      if (ws.lo[t] == ws.hi[t]) {
        ws.fixed[t] = ws.pinned[t] = 1;
        ws.v[t] = ws.lo[t];
      }
    }
  }
  return p;
}

// The search for the optimal face (Exact.solve for one problem): the active set from the
// closed form, the interior point where it fails (method auto) and the active set again from
// the interior point's face. Returns the face solves and interior-point iterations spent;
// *certified: the last face is the certified optimum (in ws.delta).
template <int W>
inline int64_t Search(Workspace& ws, int64_t n, const Prepared& p, const Options& opt,
                      bool* certified) {
  // The closed form is the first face, solved already, unless some interior sample is fixed
  // (its pin makes other knots, and so other first pins, than the ends).
  const bool closed_form = !p.fixed;
  if (opt.method == kInteriorPoint) {
    const int64_t its = InteriorPoint(ws, n, p.scale, opt);
    return its + ActiveSet<W>(ws, n, opt, false, 0.0, certified);
  }
  int64_t steps = ActiveSet<W>(ws, n, opt, closed_form, p.worst, certified);
  if (!*certified && opt.method == kAuto && !opt.Cancelled()) {
    steps += InteriorPoint(ws, n, p.scale, opt);
    steps += ActiveSet<W>(ws, n, opt, false, 0.0, certified);
  }
  return steps;
}

// The answer from the face optimum in ws.delta (morph._finish): x = base + delta with samples on
// a bound (or fixed) set to it exactly, in ws.x; J = ||D2 (demo - x)||^2; the bound violation
// and the KKT residual of x itself (relative to the problem's scale).
template <int W>
inline Answer Finish(Workspace& ws, int64_t n, double scale) {
  using P = simd::Pack<W>;
  using V = typename P::V;
  using M = typename P::M;
  const int64_t np = Padded(n);
  const double *lower = ws.lower, *upper = ws.upper, *lo = ws.lo, *hi = ws.hi;
  const double *delta = ws.delta, *base = ws.base, *demo = ws.demo;
  double *x = ws.x, *dd = ws.dd, *w = ws.w;
  const V zero = P::Splat(0.0), ulp_v = P::Splat(kRounding * kEps),
          last_t = P::Splat(static_cast<double>(n - 1)), face_tol = P::Splat(ws.violation_tol);
  V viol_v = zero, xprobe_v = zero;
  // edge: the vector may hold padding (lanes past n - 1; delta's padding is not set), kept out
  // of the sums (the vectors before it skip those selects).
  auto answer_x = [&](int64_t t, bool edge) {
    const V l = P::Load(lower + t), u = P::Load(upper + t), lt = P::Load(lo + t),
            ht = P::Load(hi + t), dl = P::Load(delta + t), b = P::Load(base + t);
    V xv = b + dl;
    // On a bound, or fixed (lower == upper: a via point, or an end fixed by its bounds): the
    // bound's value, bit for bit. A free sample beyond its bound by no more than the face's
    // violation tolerance (plus the rounding of base + delta) is put on the bound: a
    // certified answer is feasible exactly. (Most vectors have no such sample: they keep
    // base + delta, as the selects would.)
    if (edge || P::Any((dl == lt) | (dl == ht) | (l == u) | (xv < l) | (xv > u))) {
      const M inner = lt != ht;
      const M at_l = (inner & (dl == lt)) | (l == u);
      const M at_u = inner & ~at_l & (dl == ht);
      xv = P::Select(at_l, l, P::Select(at_u, u, xv));
      const V tol = ulp_v * P::Abs(xv) + face_tol;
      xv = P::Select((xv < l) & (l - xv <= tol), l, xv);
      xv = P::Select((xv > u) & (xv - u <= tol), u, xv);
    }
    P::Store(x + t, xv);
    P::Store(dd + t, xv - b);
    V probe = xv - xv, viol = P::Max(l - xv, xv - u);
    if (edge) {
      const M in = P::Iota(static_cast<double>(t)) <= last_t;
      probe = P::Select(in, probe, zero);
      viol = P::Select(in, viol, zero);
    }
    xprobe_v += probe;
    viol_v = P::Max(viol_v, viol);
  };
  int64_t t = 0;
  for (; t + W <= n; t += W) answer_x(t, false);
  for (; t < np; t += W) answer_x(t, true);
  // J and w = D2 dd (w[j + 2] = (D2 dd)_j, 0 beyond j = n - 3), over whole vectors of j. J is
  // summed in kLanes partial sums whatever W (two vectors of two lanes make one of four), so
  // that every width gives the same bits.
  const V two = P::Splat(2.0), last_j = P::Splat(static_cast<double>(n - 3));
  V cost_v[kLanes / W];
  for (V& c : cost_v) c = zero;
  auto cost_w = [&](int64_t j0, bool edge) {  // edge: some j beyond n - 3
    for (int h = 0; h < kLanes / W; ++h) {
      const int64_t j = j0 + h * W;
      V r = (P::Load(demo + j) - P::Load(x + j)) -
            two * (P::Load(demo + j + 1) - P::Load(x + j + 1)) +
            (P::Load(demo + j + 2) - P::Load(x + j + 2));
      r = r * r;
      V wj = P::Load(dd + j) - two * P::Load(dd + j + 1) + P::Load(dd + j + 2);
      if (edge) {
        const M in = P::Iota(static_cast<double>(j)) <= last_j;
        r = P::Select(in, r, zero);
        wj = P::Select(in, wj, zero);
      }
      cost_v[h] += r;
      P::Store(w + j + 2, wj);
    }
  };
  int64_t j0 = 0;
  for (; j0 + kLanes <= n - 2; j0 += kLanes) cost_w(j0, false);
  for (; j0 < np; j0 += kLanes) cost_w(j0, true);
  double cost = 0.0;
  for (const V& c : cost_v)
    for (int i = 0; i < W; ++i) cost += c[i];
  w[0] = w[1] = 0.0;
  // The KKT residual: the projected gradient step of dd, with g = D2^T D2 dd and the step
  // 1 / 16 (D2^T D2's eigenvalues are below 16, the square of the stencil 1, -2, 1's norm).
  const V sixteenth = P::Splat(1.0 / 16.0);
  V kkt_v = zero;
  auto kkt = [&](int64_t t, bool edge) {
    const V g = P::Load(w + t) - two * P::Load(w + t + 1) + P::Load(w + t + 2);
    const V e = P::Load(dd + t);
    V step = P::Abs(e - P::Min(P::Max(e - g * sixteenth, P::Load(lo + t)), P::Load(hi + t)));
    if (edge) step = P::Select(P::Iota(static_cast<double>(t)) <= last_t, step, zero);
    kkt_v = P::Max(kkt_v, step);
  };
  for (t = 0; t + W <= n; t += W) kkt(t, false);
  for (; t < np; t += W) kkt(t, true);
  Answer ans;
  ans.cost = cost;
  ans.kkt = P::HMax(kkt_v) / scale;
  ans.max_violation = P::HMax(viol_v);
  ans.status = P::HSum(xprobe_v) != 0.0 || !std::isfinite(ans.cost) ? kNotCertified : kSuccess;
  ans.iterations = 0;
  return ans;
}

// Solve one problem (mtm_jax.morph: _prepare, Exact, _finish) whose n samples are in ws.demo,
// ws.lower and ws.upper (padded: Workspace::Pad); computes in double, leaves x in ws.x.
template <int W>
inline Answer SolveOne(Workspace& ws, int64_t n, double start, double goal, const Options& opt) {
  const Prepared p = Prepare<W>(ws, n, start, goal, opt);
  if (p.status != kSuccess) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    std::fill(ws.x, ws.x + n, nan);
    return Answer{nan, nan, nan, p.status, 0};
  }
  if (!p.active) {  // the closed form: x = base exactly (lower <= base <= upper), J = 0
    std::copy(ws.base, ws.base + n, ws.x);
    return Answer{0.0, 0.0, 0.0, kSuccess, 0};
  }
  bool certified = false;
  ws.violation_tol = 0.0;
  const int64_t steps = Search<W>(ws, n, p, opt, &certified);
  Answer ans = Finish<W>(ws, n, p.scale);
  ans.iterations = static_cast<int32_t>(std::min<int64_t>(steps, INT32_MAX));
  if (!certified) ans.status = kMaxSteps;
  return ans;
}

}  // namespace mtm

#endif  // MTM_JAX_NATIVE_MORPH_H_
