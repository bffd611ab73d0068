// The primal-dual active set on spline faces (mtm_jax._face, Exact._level for one problem).
//
// A face pins some samples at their bounds; its optimum is a discrete cubic spline with knots
// at the pins next to a free sample (paper eq. 2 restricted to the free samples: the optimum's
// fourth differences vanish between knots). One face solve:
//   1. FindKnots: the ends and the pinned samples next to a free one;
//   2. SolveKnotSystem: the spline's second differences w at the knots, from the continuity of
//      its slope there (a tridiagonal system, one row per knot);
//   3. KnotMultipliers: each knot's multiplier, from the jump of w's slope across it;
//   4. EvaluateGaps: the cubic of each gap at its free samples, and their bound violations;
// Steps 1 and 4 are the passes over the samples (O(T)); 2 and 3 cost O(knots). Check() then
// reads the KKT conditions off the face, and a step's pin changes (ChangePinsAtOnce,
// ChangePinsCarefully) scan only the gaps with a violation beyond the tolerance.
#ifndef MTM_JAX_NATIVE_FACE_H_
#define MTM_JAX_NATIVE_FACE_H_

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "options.h"
#include "simd.h"
#include "workspace.h"

namespace mtm {

constexpr double kRounding = 64.0;  // rounding tolerances in ulps (mtm_jax._face.ROUNDING)
constexpr double kEps = std::numeric_limits<double>::epsilon();
constexpr double kTiny = std::numeric_limits<double>::min();
constexpr double kInf = std::numeric_limits<double>::infinity();

struct Face {
  bool exact;    // solvable with at most max_knots knots, and finite
  bool inner;    // some pinned sample is not a knot (a run of three or more pins)
  double size;   // max |delta| (tiny where 0)
  double violation_tol, multiplier_tol;
};

// D2^T D2 d at sample t (the full matrix, boundary rows included), as
// mtm_jax._problem.SecondDifference.normal_mv computes it.
inline double NormalAt(const double* dd, int64_t t, int64_t n) {
  auto w = [&](int64_t j) -> double {  // (D2 d)_j, 0 outside 0 .. n-3
    if (j < 0 || j > n - 3) return 0.0;
    return dd[j] - 2.0 * dd[j + 1] + dd[j + 2];
  };
  return w(t - 2) - 2.0 * w(t - 1) + w(t);
}

inline void SetPin(Workspace& ws, int64_t t, bool lo_side, bool hi_side) {
  ws.at_lo[t] = lo_side;
  ws.at_hi[t] = hi_side;
  ws.pinned[t] = ws.fixed[t] | lo_side | hi_side;
  ws.v[t] = hi_side ? ws.hi[t] : (ws.pinned[t] ? ws.lo[t] : 0.0);
}

// Step 1: ws.pos = the knots; ws.inner_pins = pins at a bound that are not knots. Returns
// whether some pinned sample is not a knot. Pins are sparse: the scan reads eight samples' pin
// bytes as one word and visits only the bytes set.
inline bool FindKnots(Workspace& ws, int64_t n) {
  const uint8_t* pinned = ws.pinned;
  const int64_t last = n - 1;  // the end knot (the start knot is sample 0)
  ws.pos.clear();
  ws.inner_pins.clear();
  bool inner = false;
  ws.pos.push_back(0);
  for (int64_t base = 0; base < last; base += 8) {
    uint64_t word;  // byte k: sample base + k (the bytes in memory order, little-endian)
    std::memcpy(&word, pinned + base, 8);
    if (word == 0) continue;
    if (base == 0) word &= ~uint64_t{0xFF};
    if (base + 8 > last) word &= (uint64_t{1} << (8 * (last - base))) - 1;  // (bytes from last)
    while (word != 0) {
      const int k = __builtin_ctzll(word) >> 3;
      word &= ~(uint64_t{0xFF} << (8 * k));
      const int64_t t = base + k;
      if (!pinned[t - 1] || !pinned[t + 1]) {
        ws.pos.push_back(static_cast<int32_t>(t));
      } else {
        inner = true;
        if (ws.at_lo[t] || ws.at_hi[t]) ws.inner_pins.push_back(static_cast<int32_t>(t));
      }
    }
  }
  ws.pos.push_back(static_cast<int32_t>(n - 1));
  const size_t kk = ws.pos.size();
  for (auto* a : {&ws.wk, &ws.gk, &ws.wrong, &ws.ta, &ws.tb, &ws.tc, &ws.tr, &ws.gap_worst})
    if (a->size() < kk) a->resize(kk);
  for (auto* a : {&ws.left_free, &ws.right_free, &ws.gone})
    if (a->size() < kk) a->resize(kk);
  return inner;
}

// The lengths of the gaps beside knot k: to the neighbouring knot where that side is free, 1
// where it is pinned.
inline void GapLengths(const Workspace& ws, int64_t k, double* left, double* right) {
  const int64_t p = ws.pos[k];
  *left = ws.left_free[k] ? static_cast<double>(p - ws.pos[k - 1]) : 1.0;
  *right = ws.right_free[k] ? static_cast<double>(ws.pos[k + 1] - p) : 1.0;
}

// Step 2: ws.wk = the spline's second differences at the knots (the system of _face.py: one
// row per knot, the ends inert rows with w = 0; strictly diagonally dominant, so the Thomas
// algorithm needs no pivoting).
inline void SolveKnotSystem(Workspace& ws) {
  const int64_t kk = static_cast<int64_t>(ws.pos.size());
  const int32_t* pos = ws.pos.data();
  const uint8_t* pinned = ws.pinned;
  const double* v = ws.v;
  double *a = ws.ta.data(), *b = ws.tb.data(), *c = ws.tc.data(), *r = ws.tr.data();
  ws.left_free[0] = ws.right_free[0] = ws.left_free[kk - 1] = ws.right_free[kk - 1] = 0;
  a[0] = c[0] = r[0] = 0.0;
  b[0] = 6.0;
  a[kk - 1] = c[kk - 1] = r[kk - 1] = 0.0;
  b[kk - 1] = 6.0;
  for (int64_t k = 1; k + 1 < kk; ++k) {
    const int64_t p = pos[k];
    const bool lf = !pinned[p - 1], rf = !pinned[p + 1];
    ws.left_free[k] = lf;
    ws.right_free[k] = rf;
    double nn, mm;
    GapLengths(ws, k, &nn, &mm);
    const double vk = v[p];
    const double slope_l = lf ? (vk - v[pos[k - 1]]) / nn : vk - v[p - 1];
    const double slope_r = rf ? (v[pos[k + 1]] - vk) / mm : v[p + 1] - vk;
    a[k] = lf ? nn - 1.0 / nn : 0.0;
    c[k] = rf ? mm - 1.0 / mm : 0.0;
    b[k] = 2.0 * (nn + mm) + 1.0 / nn + 1.0 / mm;
    r[k] = 6.0 * (slope_r - slope_l);
  }
  double cp = 0.0, rp = 0.0;
  for (int64_t k = 0; k < kk; ++k) {
    const double inv = 1.0 / (b[k] - a[k] * cp);
    cp = c[k] * inv;
    rp = (r[k] - a[k] * rp) * inv;
    c[k] = cp;
    r[k] = rp;
  }
  double x_next = 0.0;
  for (int64_t k = kk - 1; k >= 0; --k) {
    x_next = r[k] - c[k] * x_next;
    ws.wk[k] = x_next;
  }
}

// Step 3: ws.gk = the multipliers at the knots, (w_{p-1} - w_p) / n + (w_{p+1} - w_p) / m, a
// free neighbour's w the next knot's, a pinned one's the next knot's (runs of two) or the
// bounds' own second difference (longer runs). Returns max |w| over the knots.
inline double KnotMultipliers(Workspace& ws, int64_t n) {
  const int64_t kk = static_cast<int64_t>(ws.pos.size());
  const int32_t* pos = ws.pos.data();
  const double* v = ws.v;
  const double* wk = ws.wk.data();
  double* gk = ws.gk.data();
  double w_max = 0.0;
  for (int64_t k = 0; k < kk; ++k) w_max = std::max(w_max, std::fabs(wk[k]));
  gk[0] = gk[kk - 1] = 0.0;
  for (int64_t k = 1; k + 1 < kk; ++k) {
    const int64_t p = pos[k];
    double nn, mm;
    GapLengths(ws, k, &nn, &mm);
    const double vk = v[p];
    const bool run_l = !ws.left_free[k] && pos[k - 1] != p - 1;
    const bool run_r = !ws.right_free[k] && pos[k + 1] != p + 1;
    const double nbr_l = run_l ? v[std::max<int64_t>(p - 2, 0)] - 2.0 * v[p - 1] + vk : wk[k - 1];
    const double nbr_r = run_r ? vk - 2.0 * v[p + 1] + v[std::min<int64_t>(p + 2, n - 1)] : wk[k + 1];
    gk[k] = (nbr_l - wk[k]) / nn + (nbr_r - wk[k]) / mm;
  }
  return w_max;
}

// Step 4: delta at every sample (pinned ones their bound values, free ones the cubic of their
// gap), the free samples' violations in ws.viol and each gap's worst in ws.gap_worst. Returns
// max |delta| (+inf where not finite).
//
// A gap's cubic, r = t - p0 samples past its knot p0 of n samples:
//   delta = v_p0 + r slope + w0 r (r - 1) / 2 + dw (r^3 - r) / 6,   dw = (w1 - w0) / n,
// in Horner form. Each gap runs over whole vectors: lanes past its last free sample write
// into the next gap's samples (rewritten by that gap) or the padding, and are masked out of
// the reductions.
template <int W>
inline double EvaluateGaps(Workspace& ws, int64_t n) {
  using P = simd::Pack<W>;
  using V = typename P::V;
  using M = typename P::M;
  const int64_t kk = static_cast<int64_t>(ws.pos.size());
  const int32_t* pos = ws.pos.data();
  const uint8_t* pinned = ws.pinned;
  const double* v = ws.v;
  const double* lo = ws.lo;
  const double* hi = ws.hi;
  const double* wk = ws.wk.data();
  double* delta = ws.delta;
  double* viol = ws.viol;
  double size = 0.0;
  bool finite = true;
  const V one = P::Splat(1.0), zero = P::Splat(0.0), minus_inf = P::Splat(-kInf),
          step = P::Splat(static_cast<double>(W));
  for (int64_t k = 0; k + 1 < kk; ++k) {
    const int64_t p0 = pos[k], p1 = pos[k + 1];
    ws.gap_worst[k] = -kInf;
    delta[p0] = v[p0];
    size = std::max(size, std::fabs(v[p0]));
    if (p1 - p0 < 2) continue;
    if (pinned[p0 + 1]) {  // a run of pins between the two knots
      for (int64_t t = p0 + 1; t < p1; ++t) {
        delta[t] = v[t];
        size = std::max(size, std::fabs(v[t]));
      }
      continue;
    }
    const double ns = static_cast<double>(p1 - p0);
    const double w0 = wk[k], w1 = wk[k + 1];
    const double vk = v[p0];
    const double s1 = (ns - 1.0) * ((2.0 * ns - 1.0) * w0 + (ns + 1.0) * w1) / 6.0;
    const double slope = (v[p1] - vk - s1) / ns;
    const V vkv = P::Splat(vk), slv = P::Splat(slope), hav = P::Splat(0.5 * w0),
            dwv = P::Splat((w1 - w0) / ns / 6.0), last = P::Splat(static_cast<double>(p1 - p0));
    V localv = zero, worstv = minus_inf, probe = zero;
    V rr = P::Iota(1.0);  // t - p0
    auto cubic = [&](int64_t t, V* d, V* vi) {
      *d = vkv + rr * (slv + (rr - one) * (hav + (rr + one) * dwv));
      *vi = P::Max(P::Load(lo + t) - *d, *d - P::Load(hi + t));
      P::Store(delta + t, *d);
      P::Store(viol + t, *vi);
    };
    int64_t t = p0 + 1;
    for (; t + W <= p1; t += W, rr += step) {  // whole vectors of the gap's free samples
      V d, vi;
      cubic(t, &d, &vi);
      localv = P::Max(localv, P::Abs(d));
      worstv = P::Max(worstv, vi);
      probe += d - d;  // NaN once a value is not finite
    }
    if (t < p1) {  // the last, partial vector
      V d, vi;
      cubic(t, &d, &vi);
      const M in = rr < last;
      localv = P::Max(localv, P::Select(in, P::Abs(d), zero));
      worstv = P::Max(worstv, P::Select(in, vi, minus_inf));
      probe += P::Select(in, d - d, zero);
    }
    finite &= P::HSum(probe) == 0.0;
    ws.gap_worst[k] = P::HMax(worstv);
    size = std::max(size, P::HMax(localv));
  }
  delta[n - 1] = v[n - 1];
  return finite && size < kInf ? size : kInf;
}

// Tolerances of a face (mtm_jax._face.check): violations and multipliers to the face's
// rounding. A face with pins inside runs has multipliers from D2^T D2 of the pinned values,
// whose rounding grows with 16 (the squared norm of the stencil 1, -4, 6, -4, 1 over its
// largest entry, 70 / 6, rounded up) times the values' size; elsewhere the multipliers are
// jumps of w, exact to the rounding of w and of delta / T^2 (w's unit).
inline Face MakeFace(bool exact, bool inner, double size, double w_max, int64_t n) {
  Face face;
  face.exact = exact;
  face.inner = inner;
  face.size = size > 0.0 ? size : kTiny;
  face.violation_tol = kRounding * kEps * face.size;
  const double nd = static_cast<double>(n);
  face.multiplier_tol =
      kRounding * kEps * (inner ? 16.0 * face.size : w_max + face.size / (nd * nd));
  return face;
}

// One face solve: the optimum of the current pins (mtm_jax._face.solve_face), the free
// samples' violations in ws.viol, each gap's worst in ws.gap_worst.
template <int W>
inline Face SolveFace(Workspace& ws, int64_t n, int64_t max_knots) {
  const bool inner = FindKnots(ws, n);
  SolveKnotSystem(ws);
  const double w_max = KnotMultipliers(ws, n);
  const double size = EvaluateGaps<W>(ws, n);
  const bool finite = size < kInf && std::isfinite(w_max);
  const int64_t kk = static_cast<int64_t>(ws.pos.size());
  return MakeFace(kk <= max_knots && finite, inner, finite ? size : 0.0, w_max, n);
}

// The first face from the closed form (no pins): delta = 0, whose violations
// Prepare left in ws.viol, the worst of them worst. Nothing to solve: the knots are the ends,
// every multiplier 0.
inline Face ClosedFormFace(Workspace& ws, int64_t n, double worst) {
  ws.pos.assign({0, static_cast<int32_t>(n - 1)});
  ws.inner_pins.clear();
  for (auto* a : {&ws.wk, &ws.gk, &ws.wrong, &ws.ta, &ws.tb, &ws.tc, &ws.tr, &ws.gap_worst})
    if (a->size() < 2) a->resize(2);
  for (auto* a : {&ws.left_free, &ws.right_free, &ws.gone})
    if (a->size() < 2) a->resize(2);
  ws.wk[0] = ws.wk[1] = ws.gk[0] = ws.gk[1] = 0.0;
  ws.left_free[0] = ws.right_free[0] = ws.left_free[1] = ws.right_free[1] = 0;
  ws.gap_worst[0] = worst;
  std::fill(ws.delta, ws.delta + n, 0.0);
  return MakeFace(true, false, 0.0, 0.0, n);
}

struct Verdict {
  bool optimal;
  bool any_release;
};

// The KKT conditions of the face optimum (mtm_jax._face.check): free samples within their
// bounds and pins' multipliers of the right sign, each to the face's rounding tolerance. Marks
// the knots to release (ws.gone) and collects the other pins to release (ws.released).
inline Verdict Check(Workspace& ws, int64_t n, const Face& face) {
  bool feasible = true;
  for (size_t k = 0; k + 1 < ws.pos.size(); ++k) feasible &= !(ws.gap_worst[k] > face.violation_tol);
  const int64_t kk = static_cast<int64_t>(ws.pos.size());
  const double gtol = face.multiplier_tol;
  bool any_release = false;
  for (int64_t k = 0; k < kk; ++k) {
    const int64_t p = ws.pos[k];
    const double g = ws.gk[k];
    double wrong = ws.at_lo[p] ? -g : (ws.at_hi[p] ? g : -kInf);
    wrong = wrong > gtol ? wrong : -kInf;
    ws.wrong[k] = wrong;
    ws.gone[k] = wrong > gtol;
    any_release |= ws.gone[k];
  }
  ws.released.clear();
  if (face.inner) {  // pins inside runs of three or more: their multiplier by the stencil
    for (int32_t t : ws.inner_pins) {
      const double g = NormalAt(ws.delta, t, n);
      if ((ws.at_lo[t] && g < -gtol) || (ws.at_hi[t] && g > gtol)) {
        ws.released.push_back(t);
        any_release = true;
      }
    }
  }
  return Verdict{feasible && !any_release && face.exact, any_release};
}

// Pins the free sample t on the bound it violates.
inline void PinViolated(Workspace& ws, int64_t t) {
  const bool upper = ws.delta[t] - ws.hi[t] > ws.lo[t] - ws.delta[t];
  SetPin(ws, t, !upper, upper);
}

// The first sample t' in [t, end) whose violation is beyond tol (want) or within it (!want);
// end if none. Whole vectors: viol is read up to W - 1 samples past end (inside the workspace).
template <int W>
inline int64_t NextWhere(const double* viol, int64_t t, int64_t end, double tol, bool want) {
  using P = simd::Pack<W>;
  const unsigned flip = want ? 0u : (1u << W) - 1;
  const auto tol_v = P::Splat(tol);
  for (; t < end; t += W) {
    const unsigned bits = P::Bits(P::Load(viol + t) > tol_v) ^ flip;
    if (bits != 0) return std::min(end, t + __builtin_ctz(bits));
  }
  return end;
}

// The samples to pin in one interval of violation [r0, r1) of gap [p0, p1): where key is
// largest (on the first step, the violation per unit of the beam's compliance (t - p0)(p1 - t),
// which is where a single contact must be; else the violation), the first sample at that
// largest value; the first sample of each stretch at it where it is reached more than once
// (rare: a second scan). Each lane keeps its own largest key, its first sample and whether the
// key came again; the lanes combined give what one scan in order gives.
template <int W>
inline void PeaksOfInterval(Workspace& ws, int64_t p0, int64_t p1, int64_t r0, int64_t r1,
                            bool first_step) {
  using P = simd::Pack<W>;
  using V = typename P::V;
  using M = typename P::M;
  const double* viol = ws.viol;
  const V p0_v = P::Splat(static_cast<double>(p0)), p1_v = P::Splat(static_cast<double>(p1)),
          r1_v = P::Splat(static_cast<double>(r1)), minus_inf = P::Splat(-kInf);
  auto key = [&](int64_t t) {  // the keys of samples t .. t + W - 1, -inf from r1 on
    const V tv = P::Iota(static_cast<double>(t));
    V k = P::Load(viol + t);
    if (first_step) k = k / ((tv - p0_v) * (p1_v - tv));  // (exact: whole numbers below 2^53)
    return P::Select(tv < r1_v, k, minus_inf);
  };
  V best_v = minus_inf, at_v = P::Splat(0.0);
  M again = P::False();
  for (int64_t t = r0; t < r1; t += W) {
    const V k = key(t);
    const M gt = k > best_v;
    again = (again & ~gt) | (k == best_v);
    best_v = P::Select(gt, k, best_v);
    at_v = P::Select(gt, P::Iota(static_cast<double>(t)), at_v);
  }
  const double best = P::HMax(best_v);
  double at = static_cast<double>(r1);
  int reached = 0;
  bool tie = false;
  for (int i = 0; i < W; ++i) {
    if (!(best_v[i] == best)) continue;
    ++reached;
    tie |= again[i] != 0;
    at = std::min(at, at_v[i]);
  }
  if (!tie && reached == 1) {
    ws.adds.push_back(static_cast<int32_t>(at));
    return;
  }
  bool prev_peak = false;
  for (int64_t t = r0; t < r1; ++t) {
    const bool peak = key(t)[0] >= best;
    if (peak && !prev_peak) ws.adds.push_back(static_cast<int32_t>(t));
    prev_peak = peak;
  }
}

// Release every wrong pin; pin the peak of every interval of violation (PeaksOfInterval), not in
// a gap next to a pin released now (Exact._changes).
template <int W>
inline void ChangePinsAtOnce(Workspace& ws, double tol, bool first_step) {
  const int64_t kk = static_cast<int64_t>(ws.pos.size());
  const int32_t* pos = ws.pos.data();
  ws.adds.clear();
  for (int64_t k = 0; k + 1 < kk; ++k) {
    if (!(ws.gap_worst[k] > tol) || ws.gone[k] || ws.gone[k + 1]) continue;
    const int64_t p0 = pos[k], p1 = pos[k + 1];
    for (int64_t t = NextWhere<W>(ws.viol, p0 + 1, p1, tol, true); t < p1;) {
      const int64_t end = NextWhere<W>(ws.viol, t + 1, p1, tol, false);
      PeaksOfInterval<W>(ws, p0, p1, t, end, first_step);
      t = NextWhere<W>(ws.viol, end, p1, tol, true);
    }
  }
  for (int64_t k = 0; k < kk; ++k)
    if (ws.gone[k]) SetPin(ws, pos[k], false, false);
  for (int32_t t : ws.released) SetPin(ws, t, false, false);
  for (int32_t t : ws.adds) PinViolated(ws, t);
}

// Careful: one change per step, the pin with the most wrong multiplier (else the wrong pins
// inside runs), else the most violated free sample (Exact._careful_changes).
inline void ChangePinsCarefully(Workspace& ws, double tol) {
  const int64_t kk = static_cast<int64_t>(ws.pos.size());
  int64_t worst = 0;
  bool knot_wrong = false;
  for (int64_t k = 0; k < kk; ++k) {
    knot_wrong |= ws.wrong[k] > -kInf;
    if (ws.wrong[k] > ws.wrong[worst]) worst = k;
  }
  bool any_release = !ws.released.empty();
  for (int64_t k = 0; k < kk; ++k) any_release |= ws.gone[k];
  if (knot_wrong) {
    SetPin(ws, ws.pos[worst], false, false);
  } else {
    for (int32_t t : ws.released) SetPin(ws, t, false, false);
  }
  if (any_release) return;
  int64_t most = -1;
  double most_viol = tol;
  for (int64_t k = 0; k + 1 < kk; ++k) {
    if (!(ws.gap_worst[k] > most_viol)) continue;
    for (int64_t t = ws.pos[k] + 1; t < ws.pos[k + 1]; ++t)
      if (ws.viol[t] > most_viol) {
        most_viol = ws.viol[t];
        most = t;
      }
  }
  if (most >= 0) PinViolated(ws, most);
}

// The active set from the pins in ws.at_lo / ws.at_hi (Exact._level for one problem), or from
// the closed form's violations (closed_form: no pins but the fixed samples, all at 0). Returns
// the face solves spent (the closed form's counted as one, as the JAX backend solves it);
// ws.delta holds the last face's optimum.
template <int W>
inline int64_t ActiveSet(Workspace& ws, int64_t n, const Options& opt, bool closed_form,
                         double closed_form_worst, bool* certified) {
  if (!closed_form) {
    for (int64_t t = 0; t < n; ++t) {
      const uint8_t p = ws.fixed[t] | ws.at_lo[t] | ws.at_hi[t];
      ws.pinned[t] = p;
      ws.v[t] = ws.at_hi[t] ? ws.hi[t] : (p ? ws.lo[t] : 0.0);
    }
  }
  int64_t steps = 0;
  *certified = false;
  while (true) {
    const Face face = closed_form && steps == 0 ? ClosedFormFace(ws, n, closed_form_worst)
                                                : SolveFace<W>(ws, n, opt.max_knots);
    const Verdict verdict = Check(ws, n, face);
    const bool careful = steps >= opt.careful_after;
    const bool first_step = steps == 0;
    ++steps;
    const bool stop = verdict.optimal || steps >= opt.max_steps || !face.exact ||
                      opt.Cancelled();
    if (stop) {
      *certified = verdict.optimal;
      ws.violation_tol = face.violation_tol;
      return steps;
    }
    if (careful)
      ChangePinsCarefully(ws, face.violation_tol);
    else
      ChangePinsAtOnce<W>(ws, face.violation_tol, first_step);
  }
}

}  // namespace mtm

#endif  // MTM_JAX_NATIVE_FACE_H_
