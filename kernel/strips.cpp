// opspace._strips — the compiled elastic-strip update (one translation unit, no Pinocchio).
//
// A C++ transcription of the numpy reference of one ElasticStrip.update evaluation
// (src/opspace/strips/strip.py `_evaluate_numpy`): batched forward kinematics of the K
// configurations (BatchKinematics.forward), control points, broad-phase clearance and repulsion
// against spheres, capsules and boxes (strip_clearance, opspace.strips.geometry kernels), the
// tunnel check (check_tunnel), internal contraction forces (internal_forces), Jᵀ F by wrench
// accumulation (BatchKinematics.generalized_force) and the configuration change
// Δq = clip(α W⁻¹ Σ Jᵀ F − α k_posture (q − q_posture)). Same formulas in the same order; the numpy
// code stays the reference (tests/test_strips_kernel.py compares the two). update_strip is a
// whole ElasticStrip.update after the first: the evaluation, then _straighten (chord_targets,
// the shortcut's is_free check), the failures and _insert / _remove. Python side:
// src/opspace/strips/compiled.py.
//
// The kinematic tree is passed as arrays (the constants of BatchKinematics, read from the
// controller's Pinocchio model), so both agree exactly and no Pinocchio object crosses.
// Units: m, rad, N, N·m.

#include <nanobind/nanobind.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace nb = nanobind;

namespace {

constexpr double kTiny = 1e-12;  // geometry.py _TINY: below this a length is zero (m)
constexpr double kInf = std::numeric_limits<double>::infinity();

// ------------------------------------------------------------------------------ numpy arrays
// A C-contiguous view of an array argument of numpy type `type` (converted by numpy if needed),
// with its shape checked against `shape` (-1: any length).
struct In
{
  nb::object ref;
  const void * p = nullptr;
  std::vector<npy_intp> dims;

  In(nb::handle h, const char * name, int type, std::initializer_list<npy_intp> shape)
  {
    const int nd = (int)shape.size();
    PyObject * o = h.ptr();
    auto * a = reinterpret_cast<PyArrayObject *>(o);
    if (PyArray_Check(o) && PyArray_TYPE(a) == type && PyArray_IS_C_CONTIGUOUS(a)
        && PyArray_NDIM(a) == nd)
      ref = nb::borrow(h);
    else
    {
      PyObject * c = PyArray_FromAny(o, PyArray_DescrFromType(type), nd, nd,
                                     NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED, nullptr);
      if (!c)
      {
        PyErr_Clear();
        throw std::invalid_argument(std::string(name) + " must be an array with "
                                    + std::to_string(nd) + " dimensions");
      }
      ref = nb::steal(c);
      a = reinterpret_cast<PyArrayObject *>(c);
    }
    p = PyArray_DATA(a);
    int k = 0;
    for (npy_intp want : shape)
    {
      const npy_intp got = PyArray_DIM(a, k);
      if (want >= 0 && got != want)
        throw std::invalid_argument(std::string(name) + ": dimension " + std::to_string(k)
                                    + " must be " + std::to_string(want) + ", got "
                                    + std::to_string(got));
      dims.push_back(got);
      ++k;
    }
  }
  const double * d() const { return static_cast<const double *>(p); }
  const int64_t * i() const { return static_cast<const int64_t *>(p); }
  const npy_bool * b() const { return static_cast<const npy_bool *>(p); }
  npy_intp n(int k = 0) const { return dims[k]; }
};

// A fresh C-ordered numpy array of `type` with the given shape.
template<class T>
nb::object out(std::initializer_list<npy_intp> shape, int type, T *& data)
{
  std::vector<npy_intp> dims(shape);
  PyObject * a = PyArray_SimpleNew((int)dims.size(), dims.data(), type);
  if (!a)
    throw nb::python_error();
  data = static_cast<T *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(a)));
  return nb::steal(a);
}

std::vector<double> copy_d(const In & a)
{
  size_t n = 1;
  for (npy_intp k : a.dims)
    n *= (size_t)k;
  return std::vector<double>(a.d(), a.d() + n);
}

// ------------------------------------------------------------------------------ small algebra
inline void matmul3(const double * A, const double * B, double * C)  // C = A B (row-major 3×3)
{
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

inline void matvec3(const double * A, const double * x, double * y)  // y = A x
{
  for (int i = 0; i < 3; ++i)
    y[i] = A[3 * i] * x[0] + A[3 * i + 1] * x[1] + A[3 * i + 2] * x[2];
}

// ------------------------------------------------------------------------------ obstacles
// The obstacle arrays of one Obstacles (spheres, then capsules, then boxes; geometry.py).
struct Obs
{
  In sc, sr, ca, cab, cinv, cr, cperp, bc, bR, bh, hu;
  npy_intp S, C, B, N;

  Obs(nb::handle sc_, nb::handle sr_, nb::handle ca_, nb::handle cab_, nb::handle cinv_,
      nb::handle cr_, nb::handle cperp_, nb::handle bc_, nb::handle bR_, nb::handle bh_,
      nb::handle hu_)
    : sc(sc_, "sphere_centres", NPY_DOUBLE, {-1, 3}),
      sr(sr_, "sphere_radii", NPY_DOUBLE, {sc.n()}),
      ca(ca_, "capsule_a", NPY_DOUBLE, {-1, 3}),
      cab(cab_, "capsule_axis", NPY_DOUBLE, {ca.n(), 3}),
      cinv(cinv_, "capsule_inv_l2", NPY_DOUBLE, {ca.n()}),
      cr(cr_, "capsule_radii", NPY_DOUBLE, {ca.n()}),
      cperp(cperp_, "capsule_perp", NPY_DOUBLE, {ca.n(), 3}),
      bc(bc_, "box_centres", NPY_DOUBLE, {-1, 3}),
      bR(bR_, "box_rotations", NPY_DOUBLE, {bc.n(), 3, 3}),
      bh(bh_, "box_half_sizes", NPY_DOUBLE, {bc.n(), 3}),
      hu(hu_, "human", NPY_BOOL, {sc.n() + ca.n() + bc.n()}),
      S(sc.n()), C(ca.n()), B(bc.n()), N(sc.n() + ca.n() + bc.n())
  {
  }

  // Signed distance of the point x to obstacle o's solid (m); with g, its unit gradient ∂d/∂x
  // (geometry.py _sphere_eval, _capsule_eval, _box_eval, same operations in the same order).
  double distance(const double * x, npy_intp o, double * g) const
  {
    if (o < S)
    {
      const double * c = sc.d() + 3 * o;
      const double e0 = x[0] - c[0], e1 = x[1] - c[1], e2 = x[2] - c[2];
      const double n = std::sqrt(e0 * e0 + e1 * e1 + e2 * e2);
      if (g)
      {
        if (n > kTiny)
        {
          const double inv = 1.0 / n;
          g[0] = e0 * inv, g[1] = e1 * inv, g[2] = e2 * inv;
        }
        else
          g[0] = 0.0, g[1] = 0.0, g[2] = 1.0;
      }
      return n - sr.d()[o];
    }
    o -= S;
    if (o < C)
    {
      const double * a = ca.d() + 3 * o;
      const double * ab = cab.d() + 3 * o;
      double e[3] = {x[0] - a[0], x[1] - a[1], x[2] - a[2]};
      double t = e[0] * ab[0] + e[1] * ab[1] + e[2] * ab[2];
      t *= cinv.d()[o];
      t = std::min(std::max(t, 0.0), 1.0);
      for (int k = 0; k < 3; ++k)
        e[k] -= t * ab[k];
      const double n = std::sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
      if (g)
      {
        if (n > kTiny)
        {
          const double inv = 1.0 / n;
          g[0] = e[0] * inv, g[1] = e[1] * inv, g[2] = e[2] * inv;
        }
        else
        {
          const double * pp = cperp.d() + 3 * o;
          g[0] = pp[0], g[1] = pp[1], g[2] = pp[2];
        }
      }
      return n - cr.d()[o];
    }
    o -= C;
    const double * c = bc.d() + 3 * o;
    const double * R = bR.d() + 9 * o;  // R[3 j + i]: (j, i) entry, column i = box axis i
    const double * h = bh.d() + 3 * o;
    const double dx[3] = {x[0] - c[0], x[1] - c[1], x[2] - c[2]};
    double loc[3], q[3], qp[3];
    for (int i = 0; i < 3; ++i)
    {
      loc[i] = R[i] * dx[0] + R[3 + i] * dx[1] + R[6 + i] * dx[2];
      q[i] = std::abs(loc[i]) - h[i];
      qp[i] = std::max(q[i], 0.0);
    }
    const double qmax = std::max(std::max(q[0], q[1]), q[2]);
    const bool outside = qmax > 0.0;
    const double nout = std::sqrt(qp[0] * qp[0] + qp[1] * qp[1] + qp[2] * qp[2]);
    if (g)
    {
      const double inv = 1.0 / (outside ? nout : 1.0);
      const bool k0 = (q[0] >= q[1]) && (q[0] >= q[2]);
      const bool k1 = !k0 && (q[1] >= q[2]);
      const double face[3] = {k0 ? 1.0 : 0.0, k1 ? 1.0 : 0.0, (k0 || k1) ? 0.0 : 1.0};
      double gl[3];
      for (int i = 0; i < 3; ++i)
        gl[i] = (loc[i] >= 0.0 ? 1.0 : -1.0) * (outside ? qp[i] * inv : face[i]);
      for (int j = 0; j < 3; ++j)
        g[j] = R[3 * j] * gl[0] + R[3 * j + 1] * gl[1] + R[3 * j + 2] * gl[2];
    }
    return outside ? nout : qmax;
  }
};

// ------------------------------------------------------------------------------ the strip kernel
struct Strip
{
  // tree (BatchKinematics): elementary joint e (0-based) has parent frame parent[e] (0 = world,
  // f = frame of elementary joint f − 1), placement (Rp, tp), local axis, q index
  int nj = 0, nq = 0, P = 0, G = 0;
  std::vector<int> parent, iq;
  std::vector<char> revolute;
  std::vector<double> Rp, tp, RpK1, RpK2, Rpa, axis;
  std::vector<int> pelem;           // (P,) frame of each control point
  std::vector<double> plocal, rho;  // (P, 3) in that frame, radii (P,)
  std::vector<int> glo, ghi, gelem;  // groups of points on one frame
  std::vector<double> gmid, grad;    // bounding sphere centre (local) and radius
  // strip parameters
  double k_c = 0, k_r = 0, d0 = 0, d0_human = 0, d_min = 0, d_min_human = 0, spacing = 0;
  double step = 0, c_posture = 0;
  bool move_start = true, posture = false;
  std::vector<double> Winv, max_step, q_posture;
  std::vector<char> posture_on;
  // the whole update's constants (configure_update)
  double straighten = 0.0, shortcut_margin = 0.0, along_horizon = kInf;
  long max_configs = 0;
  std::vector<char> active;
  // work buffers
  std::vector<double> gc, F, W, bsph, shifts;

  Strip(nb::handle parent_, nb::handle R_place, nb::handle t_place, nb::handle revolute_,
        nb::handle axis_local, nb::handle idx_q, int nq_, nb::handle point_elem,
        nb::handle point_local, nb::handle radii, nb::handle group_lo, nb::handle group_hi,
        nb::handle group_mid, nb::handle group_radius)
  {
    In par(parent_, "parent", NPY_INT64, {-1});
    nj = (int)par.n();
    nq = nq_;
    In R(R_place, "R_place", NPY_DOUBLE, {nj, 3, 3}), t(t_place, "t_place", NPY_DOUBLE, {nj, 3});
    In rv(revolute_, "revolute", NPY_BOOL, {nj}), ax(axis_local, "axis_local", NPY_DOUBLE, {nj, 3});
    In q(idx_q, "idx_q", NPY_INT64, {nj});
    In pe(point_elem, "point_elem", NPY_INT64, {-1});
    P = (int)pe.n();
    In pl(point_local, "point_local", NPY_DOUBLE, {P, 3}), rr(radii, "radii", NPY_DOUBLE, {P});
    In lo(group_lo, "group_lo", NPY_INT64, {-1});
    G = (int)lo.n();
    In hi(group_hi, "group_hi", NPY_INT64, {G}), gm(group_mid, "group_mid", NPY_DOUBLE, {G, 3});
    In gr(group_radius, "group_radius", NPY_DOUBLE, {G});
    for (int e = 0; e < nj; ++e)
    {
      const int p = (int)par.i()[e];
      const int k = (int)q.i()[e];
      if (p < 0 || p > e || k < 0 || k >= nq)
        throw std::invalid_argument("parent/idx_q out of range (parents must precede children)");
      parent.push_back(p);
      iq.push_back(k);
      revolute.push_back(rv.b()[e] ? 1 : 0);
    }
    Rp = copy_d(R), tp = copy_d(t), axis = copy_d(ax);
    RpK1.assign(9 * nj, 0.0), RpK2.assign(9 * nj, 0.0), Rpa.assign(3 * nj, 0.0);
    for (int e = 0; e < nj; ++e)
    {
      const double * a = &axis[3 * e];
      const double K1[9] = {0, -a[2], a[1], a[2], 0, -a[0], -a[1], a[0], 0};  // [a]×
      double K2[9];
      matmul3(K1, K1, K2);
      matmul3(&Rp[9 * e], K1, &RpK1[9 * e]);
      matmul3(&Rp[9 * e], K2, &RpK2[9 * e]);
      matvec3(&Rp[9 * e], a, &Rpa[3 * e]);
    }
    for (int i = 0; i < P; ++i)
    {
      const int f = (int)pe.i()[i];
      if (f < 0 || f > nj)
        throw std::invalid_argument("point_elem out of range");
      pelem.push_back(f);
    }
    plocal = copy_d(pl), rho = copy_d(rr);
    for (int g = 0; g < G; ++g)
    {
      const int a = (int)lo.i()[g], b = (int)hi.i()[g];
      if (a < 0 || b > P || a >= b)
        throw std::invalid_argument("group ranges out of range");
      for (int i = a; i < b; ++i)
        if (pelem[i] != pelem[a])
          throw std::invalid_argument("a group's points must ride on one joint");
      glo.push_back(a), ghi.push_back(b), gelem.push_back(pelem[a]);
    }
    gmid = copy_d(gm), grad = copy_d(gr);
    Winv.assign(nq, 0.0), max_step.assign(nq, 0.0), q_posture.assign(nq, 0.0);
    posture_on.assign(nq, 0);
    active.assign(nq, 1);
  }

  // The strip's constant parameters (StripParams, the metric's W⁻¹ with inactive coordinates 0,
  // the per-coordinate clamp; posture: c = α k_posture, q_posture, mask; None: no posture).
  void configure(double k_c_, double k_r_, double d0_, double d0_human_, double d_min_,
                 double d_min_human_, double spacing_, double step_, bool move_start_,
                 nb::handle Winv_, nb::handle max_step_, double c_posture_, nb::handle q_posture_,
                 nb::handle posture_mask)
  {
    k_c = k_c_, k_r = k_r_, d0 = d0_, d0_human = d0_human_, d_min = d_min_;
    d_min_human = d_min_human_, spacing = spacing_, step = step_, move_start = move_start_;
    Winv = copy_d(In(Winv_, "Winv", NPY_DOUBLE, {nq}));
    max_step = copy_d(In(max_step_, "max_step", NPY_DOUBLE, {nq}));
    posture = !q_posture_.is_none() && c_posture_ > 0.0;
    c_posture = c_posture_;
    if (posture)
    {
      q_posture = copy_d(In(q_posture_, "q_posture", NPY_DOUBLE, {nq}));
      In m(posture_mask, "posture_mask", NPY_BOOL, {nq});
      for (int k = 0; k < nq; ++k)
        posture_on[k] = m.b()[k] ? 1 : 0;
    }
  }

  // Forward kinematics of configuration q into frames R (nj+1, 3, 3), o (nj+1, 3), world axes
  // ax (nj, 3), points x (P, 3), group centres c (G, 3).
  void forward(const double * q, double * R, double * o, double * ax, double * x, double * c) const
  {
    static const double I3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    std::copy(I3, I3 + 9, R);
    o[0] = o[1] = o[2] = 0.0;
    for (int e = 0; e < nj; ++e)
    {
      const double qe = q[iq[e]];
      const int f = parent[e];
      double Rl[9], tl[3];
      if (revolute[e])
      {
        const double s = std::sin(qe), cc = 1.0 - std::cos(qe);
        for (int k = 0; k < 9; ++k)
          Rl[k] = s * RpK1[9 * e + k] + cc * RpK2[9 * e + k] + Rp[9 * e + k];
        for (int k = 0; k < 3; ++k)
          tl[k] = tp[3 * e + k];
      }
      else
      {
        for (int k = 0; k < 9; ++k)
          Rl[k] = Rp[9 * e + k];
        for (int k = 0; k < 3; ++k)
          tl[k] = qe * Rpa[3 * e + k] + tp[3 * e + k];
      }
      double * Re = R + 9 * (e + 1);
      double * oe = o + 3 * (e + 1);
      matmul3(R + 9 * f, Rl, Re);
      matvec3(R + 9 * f, tl, oe);
      for (int k = 0; k < 3; ++k)
        oe[k] += o[3 * f + k];
      matvec3(Re, &axis[3 * e], ax + 3 * e);
    }
    for (int i = 0; i < P; ++i)
    {
      const int f = pelem[i];
      matvec3(R + 9 * f, &plocal[3 * i], x + 3 * i);
      for (int k = 0; k < 3; ++k)
        x[3 * i + k] += o[3 * f + k];
    }
    for (int g = 0; g < G; ++g)
    {
      const int f = gelem[g];
      matvec3(R + 9 * f, &gmid[3 * g], c + 3 * g);
      for (int k = 0; k < 3; ++k)
        c[3 * g + k] += o[3 * f + k];
    }
  }

  // Q = Σ_i J_iᵀ F_i (nq,) of one configuration: wrenches [F; p × F] at the world origin summed
  // up the tree, Q_e = S_e · W_e with S_e = [o_e × ω_e; ω_e] (revolute) or [ω_e; 0] (prismatic).
  void generalized_force(const double * o, const double * ax, const double * x, const double * Fp,
                         double * Q)
  {
    W.assign(6 * (nj + 1), 0.0);
    for (int i = 0; i < P; ++i)
    {
      const int f = pelem[i];
      if (f == 0)
        continue;
      const double * p = x + 3 * i;
      const double * Fi = Fp + 3 * i;
      double * w = &W[6 * f];
      w[0] += Fi[0], w[1] += Fi[1], w[2] += Fi[2];
      w[3] += p[1] * Fi[2] - p[2] * Fi[1];
      w[4] += p[2] * Fi[0] - p[0] * Fi[2];
      w[5] += p[0] * Fi[1] - p[1] * Fi[0];
    }
    for (int e = nj - 1; e >= 0; --e)
    {
      const double * w = &W[6 * (e + 1)];
      const double * a = ax + 3 * e;
      double tau;
      if (revolute[e])
      {
        const double * oe = o + 3 * (e + 1);
        const double v0 = oe[1] * a[2] - oe[2] * a[1], v1 = oe[2] * a[0] - oe[0] * a[2],
                     v2 = oe[0] * a[1] - oe[1] * a[0];
        tau = v0 * w[0] + v1 * w[1] + v2 * w[2] + a[0] * w[3] + a[1] * w[4] + a[2] * w[5];
      }
      else
        tau = a[0] * w[0] + a[1] * w[1] + a[2] * w[2];
      Q[iq[e]] = tau;
      const int f = parent[e];
      if (f > 0)
        for (int k = 0; k < 6; ++k)
          W[6 * f + k] += w[k];
    }
  }

  // Obstacle k's motion as configuration j meets it (strip_clearance's moving obstacles): its
  // velocity vel (N, 3) times the arrival time tj[j] (s), reflected at the learned turning points
  // tlo / thi (N, 3) of its reference point (clearance.predicted_shift); vel null: at rest.
  struct Motion
  {
    const double *vel = nullptr, *tlo = nullptr, *thi = nullptr, *tj = nullptr;
  };

  // the position x of a point that started at c, reflected at lo <= c <= hi (clearance._reflect)
  static double reflect(double x, double c, double lo, double hi)
  {
    if (std::isfinite(lo) && std::isfinite(hi) && hi - lo > 1e-9 && c >= lo && c <= hi)
    {
      const double L2 = 2.0 * (hi - lo);
      double y = std::fmod(x - lo, L2);
      if (y < 0.0)
        y += L2;
      return lo + std::min(y, L2 - y);
    }
    if (x > hi && c <= hi)
      return 2.0 * hi - x;
    if (x < lo && c >= lo)
      return 2.0 * lo - x;
    return x;
  }

  // whether configuration j meets the obstacles displaced (moving, and t_j > 0)
  static bool moving(const Motion & mo, npy_intp j) { return mo.vel && mo.tj[j] != 0.0; }

  // the shift s (3,) of obstacle k as configuration j meets it: velocity_k t_j (reflected at the
  // turning points, if any); needs bsph (bounds)
  void shift(const Motion & mo, npy_intp j, npy_intp k, double * s) const
  {
    for (int u = 0; u < 3; ++u)
    {
      s[u] = mo.vel[3 * k + u] * mo.tj[j];
      if (mo.tlo || mo.thi)
      {
        const double c = bsph[4 * k + u];
        s[u] = reflect(c + s[u], c, mo.tlo ? mo.tlo[3 * k + u] : -kInf,
                       mo.thi ? mo.thi[3 * k + u] : kInf) - c;
      }
    }
  }

  // the query point of p against an obstacle shifted by s: p − s (p itself when s is null)
  static const double * shifted(const double * p, const double * s, double * q)
  {
    if (!s)
      return p;
    q[0] = p[0] - s[0], q[1] = p[1] - s[1], q[2] = p[2] - s[2];
    return q;
  }

  // the query point p of configuration j against obstacle k: p − s_k(t_j) (shift)
  const double * query(const Motion & mo, const double * p, npy_intp j, npy_intp k,
                       double * q) const
  {
    if (!moving(mo, j))
      return p;
    double s[3];
    shift(mo, j, k, s);
    return shifted(p, s, q);
  }

  // bounding spheres bsph (N, 4) of the obstacles (clearance.obstacle_bounds): a point x farther
  // than d_cap + ρ + r_k from centre c_k is farther than d_cap from obstacle k, so its exact
  // distance is skipped where it can change nothing (1e-9 m of margin against round-off)
  void bounds(const Obs & ob)
  {
    const npy_intp N = ob.N;
    bsph.resize((size_t)(4 * N));
    for (npy_intp k = 0; k < N; ++k)
    {
      double * b = &bsph[4 * k];
      if (k < ob.S)
        b[0] = ob.sc.d()[3 * k], b[1] = ob.sc.d()[3 * k + 1], b[2] = ob.sc.d()[3 * k + 2],
        b[3] = ob.sr.d()[k];
      else if (k < ob.S + ob.C)
      {
        const npy_intp c = k - ob.S;
        const double * a = ob.ca.d() + 3 * c;
        const double * ab = ob.cab.d() + 3 * c;
        for (int u = 0; u < 3; ++u)
          b[u] = a[u] + 0.5 * ab[u];
        b[3] = ob.cr.d()[c] + 0.5 * std::sqrt(ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]);
      }
      else
      {
        const npy_intp c = k - ob.S - ob.C;
        const double * h = ob.bh.d() + 3 * c;
        for (int u = 0; u < 3; ++u)
          b[u] = ob.bc.d()[3 * c + u];
        b[3] = std::sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2]);
      }
    }
  }

  bool far(const double * p, npy_intp k, double reach, double d_cap) const
  {
    const double * b = &bsph[4 * k];
    const double e0 = p[0] - b[0], e1 = p[1] - b[1], e2 = p[2] - b[2];
    const double r = d_cap + reach + b[3] + 1e-9;
    return e0 * e0 + e1 * e1 + e2 * e2 > r * r;
  }

  // The clearance of n configurations (strip_clearance; after forward(): points x (n, P, 3),
  // group centres gc): dist, hdist (n, P) capped at d_cap, human (n, P); with d0v (N,) each
  // point's deepest intrusion key d − d0_k into kbest and its obstacle into act (kbest 0, act −1
  // on entry), for the repulsion. Returns the number of point–obstacle pairs evaluated.
  long clearance_pass(npy_intp n, const double * x, const Obs & ob, const Motion & mo,
                      double d_cap, const double * d0v, double * dist, double * hdist,
                      npy_bool * human, double * kbest, npy_intp * act)
  {
    const npy_intp N = ob.N;
    long pairs = 0;
    for (npy_intp k = 0; k < n * P; ++k)
      dist[k] = hdist[k] = d_cap, human[k] = 0;
    bounds(ob);
    for (npy_intp j = 0; j < n && N > 0; ++j)
    {
      // a sphere (cj, rj) around the whole configuration: obstacles far from it are skipped
      const double * gj = &gc[j * G * 3];
      double lo[3] = {kInf, kInf, kInf}, hi[3] = {-kInf, -kInf, -kInf}, cj[3], rj = 0.0;
      for (int g = 0; g < G; ++g)
        for (int u = 0; u < 3; ++u)
          lo[u] = std::min(lo[u], gj[3 * g + u]), hi[u] = std::max(hi[u], gj[3 * g + u]);
      for (int u = 0; u < 3; ++u)
        cj[u] = 0.5 * (lo[u] + hi[u]);
      for (int g = 0; g < G; ++g)
      {
        const double e0 = gj[3 * g] - cj[0], e1 = gj[3 * g + 1] - cj[1], e2 = gj[3 * g + 2] - cj[2];
        rj = std::max(rj, std::sqrt(e0 * e0 + e1 * e1 + e2 * e2) + grad[g]);
      }
      // the obstacles' shifts as configuration j meets them: once per (j, k), not per point
      const bool mv = moving(mo, j);
      if (mv)
      {
        shifts.resize((size_t)(3 * N));
        for (npy_intp k = 0; k < N; ++k)
          shift(mo, j, k, &shifts[3 * k]);
      }
      for (npy_intp k = 0; k < N; ++k)
      {
        double qb[3];
        const double * sk = mv ? &shifts[3 * k] : nullptr;
        if (far(shifted(cj, sk, qb), k, rj + 1e-9, d_cap))
          continue;
        for (int g = 0; g < G; ++g)
        {
          // broad phase: the group's bounding sphere comes within d_cap of the obstacle
          const double * cg = shifted(gj + 3 * g, sk, qb);
          if (far(cg, k, grad[g], d_cap) || !(ob.distance(cg, k, nullptr) - grad[g] < d_cap))
            continue;
          const bool hk = ob.hu.b()[k];
          pairs += ghi[g] - glo[g];
          for (int i = glo[g]; i < ghi[g]; ++i)
          {
            const npy_intp pi = j * P + i;
            const double * xq = shifted(x + 3 * pi, sk, qb);
            if (far(xq, k, rho[i], d_cap))
              continue;
            const double d = ob.distance(xq, k, nullptr) - rho[i];
            if (d < dist[pi])
              dist[pi] = d, human[pi] = hk;
            else if (d == dist[pi] && hk)
              human[pi] = 1;
            if (hk && d < hdist[pi])
              hdist[pi] = d;
            if (d0v)
            {
              const double key = d - d0v[k];
              if (key < 0.0 && key < kbest[pi])
                kbest[pi] = key, act[pi] = k;
            }
          }
        }
      }
    }
    return pairs;
  }

  // The per-obstacle arrays of the prediction (velocity (N, 3), learned turning points), read
  // when a velocity is given with speed > 0 and there are obstacles (else at rest).
  struct MotionIn
  {
    nb::object vref, lref, href;
    const double *vel = nullptr, *tlo = nullptr, *thi = nullptr;

    MotionIn(nb::handle velocity, nb::handle turn_lo, nb::handle turn_hi, double speed, npy_intp N)
    {
      if (velocity.is_none() || !(speed > 0.0) || N <= 0)
        return;
      In v(velocity, "velocity", NPY_DOUBLE, {N, 3});
      vref = v.ref, vel = v.d();
      if (!turn_lo.is_none())
      {
        In a(turn_lo, "turn_lo", NPY_DOUBLE, {N, 3});
        lref = a.ref, tlo = a.d();
      }
      if (!turn_hi.is_none())
      {
        In a(turn_hi, "turn_hi", NPY_DOUBLE, {N, 3});
        href = a.ref, thi = a.d();
      }
    }
  };

  // One evaluation's results (n configurations), the buffers of evaluate(); the fields of
  // StripEvaluation (strip.py), crowded[j] for configuration j + 1.
  struct Evaluation
  {
    npy_intp n = 0;
    std::vector<double> x, R, o, ax, dist, hdist, fext, pot, steps, gaps, seg, dq, Qn, tj, kbest;
    std::vector<npy_bool> human, incol, broken, need, crowded;
    std::vector<npy_intp> act;
    long pairs = 0, n_broken = 0;
    double min_clear = kInf, min_clear_h = kInf, length = 0.0, moved = 0.0;
    bool any_col = false, any_need = false, any_crowded = false;
  } ev;

  static void check_q(const double * Q, npy_intp n, int nq)
  {
    for (npy_intp k = 0; k < n * nq; ++k)
      if (!std::isfinite(Q[k]))
        throw std::invalid_argument("q has non-finite entries");
  }

  // rest (n−1, P): written in place (rest[0]), so it must be the strip's own array
  static double * rest_of(nb::handle rest_, npy_intp n, int P)
  {
    PyObject * ro = rest_.ptr();
    auto * ra = reinterpret_cast<PyArrayObject *>(ro);
    if (!PyArray_Check(ro) || PyArray_TYPE(ra) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(ra)
        || !PyArray_ISWRITEABLE(ra) || PyArray_NDIM(ra) != 2 || PyArray_DIM(ra, 0) != n - 1
        || PyArray_DIM(ra, 1) != P)
      throw std::invalid_argument("rest must be a writeable C-contiguous float64 (n-1, P) array");
    return static_cast<double *>(PyArray_DATA(ra));
  }

  // One evaluation of the strip (see the module comment) into ev. Q (n, nq) configurations,
  // rest (n−1, P) rest distances (rest[0] is set to the first segment's current lengths, as the
  // reference). With cols (m,) and targets tg (n, m), the JointTask projection is applied to Δq
  // (Δq[:, cols] = targets − Q[:, cols], Δq[-1] = 0, clamped to 4 max_step). With mi.vel (N, 3)
  // (speed > 0), obstacle k is met by configuration j where it will be when the robot gets
  // there: translated by velocity_k t_j, t_j = min(along_j / speed, horizon), along_j the path
  // length of the fastest control point from the robot (strip_clearance's ``t``); with turning
  // points (N, 3) the motion of obstacle k's reference point c_k (its bounding-sphere centre)
  // reflects there (clearance.predicted_shift).
  void evaluate(const double * Q, npy_intp n, double * rest, const Obs & ob, const MotionIn & mi,
                double speed, double horizon, const int64_t * cols, npy_intp m, const double * tg)
  {
    Evaluation & e = ev;
    e.n = n;
    const npy_intp N = ob.N;
    bool has_h = false;
    for (npy_intp k = 0; k < N; ++k)
      has_h = has_h || ob.hu.b()[k];
    const double d_cap = std::max(has_h ? d0_human : d0, 2.0 * spacing);
    e.x.resize((size_t)(n * P * 3)), e.R.resize((size_t)(n * (nj + 1) * 9));
    e.o.resize((size_t)(n * (nj + 1) * 3)), e.ax.resize((size_t)(n * nj * 3));
    e.dist.resize((size_t)(n * P)), e.hdist.resize((size_t)(n * P)), e.human.resize((size_t)(n * P));
    e.fext.assign((size_t)(n * P * 3), 0.0), e.pot.assign((size_t)(n * P), 0.0);
    e.steps.resize((size_t)((n - 1) * P)), e.gaps.resize((size_t)((n - 1) * P));
    e.incol.resize((size_t)n), e.broken.resize((size_t)(n - 1)), e.seg.resize((size_t)(n - 1));
    e.dq.resize((size_t)(n * nq)), e.Qn.resize((size_t)(n * nq));
    e.need.resize((size_t)(n - 1)), e.crowded.resize((size_t)std::max<npy_intp>(n - 2, 0));
    double *x = e.x.data(), *dist = e.dist.data(), *hdist = e.hdist.data();
    double *fext = e.fext.data(), *pot = e.pot.data(), *steps = e.steps.data();
    double *gaps = e.gaps.data(), *seg = e.seg.data(), *dq = e.dq.data();
    npy_bool *human = e.human.data(), *incol = e.incol.data(), *broken = e.broken.data();

    // kinematics of every configuration
    gc.resize((size_t)(n * G * 3));
    for (npy_intp j = 0; j < n; ++j)
      forward(Q + j * nq, &e.R[j * 9 * (nj + 1)], &e.o[j * 3 * (nj + 1)], &e.ax[j * 3 * nj],
              x + j * 3 * P, &gc[j * 3 * G]);

    // segment lengths, the fastest control point's path length, arrival times
    std::vector<double> total((size_t)P, 0.0);
    e.tj.assign((size_t)n, 0.0);
    for (npy_intp j = 0; j + 1 < n; ++j)
    {
      double sm = -kInf;
      for (int i = 0; i < P; ++i)
      {
        const double * a = x + 3 * (j * P + i);
        const double * b = a + 3 * P;
        const double e0 = b[0] - a[0], e1 = b[1] - a[1], e2 = b[2] - a[2];
        const double s = std::sqrt(e0 * e0 + e1 * e1 + e2 * e2);
        steps[j * P + i] = s;
        sm = std::max(sm, s);
        total[i] += s;
      }
      seg[j] = sm;
    }
    if (mi.vel)
    {
      double along = 0.0;
      for (npy_intp j = 1; j < n; ++j)
        along += seg[j - 1], e.tj[j] = std::min(along / speed, horizon);
    }
    const Motion mo{mi.vel, mi.vel ? mi.tlo : nullptr, mi.vel ? mi.thi : nullptr, e.tj.data()};

    // clearance and repulsion (strip_clearance): broad phase on the groups' bounding spheres
    e.kbest.assign((size_t)(n * P), 0.0);
    e.act.assign((size_t)(n * P), -1);
    std::vector<double> d0v((size_t)N, d0);
    if (has_h)
      for (npy_intp k = 0; k < N; ++k)
        if (ob.hu.b()[k])
          d0v[k] = d0_human;
    e.pairs = clearance_pass(n, x, ob, mo, d_cap, d0v.data(), dist, hdist, human, e.kbest.data(),
                             e.act.data());
    for (npy_intp pi = 0; pi < n * P; ++pi)
      if (e.act[pi] >= 0)
      {
        double gr[3], qb[3];
        ob.distance(query(mo, x + 3 * pi, pi / P, e.act[pi], qb), e.act[pi], gr);
        const double pen = -e.kbest[pi];
        pot[pi] = 0.5 * k_r * pen * pen;
        const double s = k_r * pen;
        for (int c = 0; c < 3; ++c)
          fext[3 * pi + c] = s * gr[c];
      }

    // tunnel (check_tunnel with d_min_human near people) and segment lengths
    bool any_h = false;
    for (npy_intp k = 0; k < n * P; ++k)
      any_h = any_h || human[k];
    double min_clear = kInf, min_clear_h = kInf;
    for (npy_intp j = 0; j < n; ++j)
    {
      bool col = false;
      for (int i = 0; i < P; ++i)
      {
        const npy_intp pi = j * P + i;
        const double c = std::min(dist[pi], hdist[pi]);
        const double dm = (any_h && human[pi]) ? d_min_human : d_min;
        col = col || (c < dm);
        min_clear = std::min(min_clear, dist[pi]);
        min_clear_h = std::min(min_clear_h, hdist[pi]);
      }
      incol[j] = col;
    }
    if (!has_h)
      min_clear_h = kInf;
    for (npy_intp j = 0; j + 1 < n; ++j)
    {
      bool br = false;
      for (int i = 0; i < P; ++i)
      {
        const double ca_ = std::max(std::min(dist[j * P + i], hdist[j * P + i]), 0.0);
        const double cb_ = std::max(std::min(dist[(j + 1) * P + i], hdist[(j + 1) * P + i]), 0.0);
        const double gp = steps[j * P + i] - (ca_ + cb_);
        gaps[j * P + i] = gp;
        br = br || (gp > 0.0);
      }
      broken[j] = br;
    }
    // structure (ElasticStrip.update): segments that need a configuration inserted (a gap, or
    // longer than 1.5 spacing); interior configurations j + 1 whose two segments are together
    // shorter than 0.75 spacing (removal candidates; never the one next to the robot)
    e.any_need = e.any_crowded = e.any_col = false;
    e.n_broken = 0;
    for (npy_intp j = 0; j + 1 < n; ++j)
    {
      e.need[j] = broken[j] || seg[j] > 1.5 * spacing;
      e.any_need = e.any_need || e.need[j];
      e.n_broken += broken[j] ? 1 : 0;
    }
    for (npy_intp j = 0; j + 2 < n; ++j)
    {
      e.crowded[j] = j > 0 && seg[j] + seg[j + 1] < 0.75 * spacing;
      e.any_crowded = e.any_crowded || e.crowded[j];
    }
    for (npy_intp j = 0; j < n; ++j)
      e.any_col = e.any_col || incol[j];
    double length = 0.0;
    for (int i = 0; i < P; ++i)
      length = std::max(length, total[i]);
    for (int i = 0; i < P; ++i)  // the executor moves q^0 along the first segment
      rest[i] = std::max(steps[i], 1e-9);
    e.min_clear = min_clear, e.min_clear_h = min_clear_h, e.length = length;

    // forces: internal contraction (interior configurations) + repulsion → Jᵀ F → Δq
    F.assign((size_t)(P * 3), 0.0);
    for (npy_intp j = 0; j < n; ++j)
    {
      const double * xj = x + 3 * j * P;
      for (int i = 0; i < P; ++i)
      {
        double * Fi = &F[3 * i];
        const double * fe = fext + 3 * (j * P + i);
        if (j > 0 && j + 1 < n)
        {
          const double da = rest[(j - 1) * P + i], db = rest[j * P + i];
          const double s = da + db;
          const double r = s > 1e-12 ? da / s : 0.5;
          for (int c = 0; c < 3; ++c)
            Fi[c] = k_c * ((1.0 - r) * xj[3 * (i - P) + c] + r * xj[3 * (i + P) + c]
                           - xj[3 * i + c]) + fe[c];
        }
        else
          Fi[0] = fe[0], Fi[1] = fe[1], Fi[2] = fe[2];
      }
      double * dqj = dq + j * nq;
      for (int k = 0; k < nq; ++k)
        dqj[k] = 0.0;
      generalized_force(&e.o[j * 3 * (nj + 1)], &e.ax[j * 3 * nj], x + j * 3 * P, F.data(), dqj);
      const double * qj = Q + j * nq;
      for (int k = 0; k < nq; ++k)
      {
        double v = step * dqj[k] * Winv[k];
        if (posture && posture_on[k])
          v -= c_posture * (qj[k] - q_posture[k]);
        if (j == n - 1 || (j == 0 && !move_start))
          v = 0.0;
        dqj[k] = std::min(std::max(v, -max_step[k]), max_step[k]);
      }
    }
    // the joint task's projection, then the next configurations Q + Δq and max |Δq|
    if (cols)
    {
      for (npy_intp j = 0; j < n; ++j)
        for (npy_intp c = 0; c < m; ++c)
        {
          const int64_t k = cols[c];
          dq[j * nq + k] = tg[j * m + c] - Q[j * nq + k];
        }
      for (int k = 0; k < nq; ++k)
        dq[(n - 1) * nq + k] = 0.0;
      for (npy_intp j = 0; j < n; ++j)
        for (int k = 0; k < nq; ++k)
          dq[j * nq + k] = std::min(std::max(dq[j * nq + k], -4.0 * max_step[k]),
                                    4.0 * max_step[k]);
    }
    double moved = 0.0;
    for (npy_intp k = 0; k < n * nq; ++k)
    {
      e.Qn[k] = Q[k] + dq[k];
      moved = std::max(moved, std::abs(dq[k]));
    }
    e.moved = moved;
  }

  // the task columns (m,) of a JointTask and its targets (n, m), checked; null without a task
  struct TaskIn
  {
    std::unique_ptr<In> cols, tg;
    const int64_t * c = nullptr;
    const double * t = nullptr;
    npy_intp m = 0;

    TaskIn(nb::handle task_cols, nb::handle targets, npy_intp n, int nq)
    {
      if (task_cols.is_none())
        return;
      cols = std::make_unique<In>(task_cols, "task_cols", NPY_INT64, std::initializer_list<npy_intp>{-1});
      m = cols->n();
      tg = std::make_unique<In>(targets, "targets", NPY_DOUBLE, std::initializer_list<npy_intp>{n, m});
      for (npy_intp k = 0; k < m; ++k)
        if (cols->i()[k] < 0 || cols->i()[k] >= nq)
          throw std::invalid_argument("task_cols out of range");
      c = cols->i(), t = tg->d();
    }
  };

  template<class T>
  static nb::object copy_out(std::initializer_list<npy_intp> shape, int type, const T * v)
  {
    T * d;
    nb::object a = out(shape, type, d);
    size_t count = 1;
    for (npy_intp k : shape)
      count *= (size_t)k;
    std::copy(v, v + count, d);
    return a;
  }

  // The evaluation of the strip (evaluate(), see there) as StripUpdate's arrays (compiled.py).
  nb::tuple update(nb::handle Q_, nb::handle rest_, nb::handle sc, nb::handle sr, nb::handle ca,
                   nb::handle cab, nb::handle cinv, nb::handle cr, nb::handle cperp, nb::handle bc,
                   nb::handle bR, nb::handle bh, nb::handle hu, nb::handle task_cols,
                   nb::handle targets, nb::handle velocity, double speed, double horizon,
                   nb::handle turn_lo, nb::handle turn_hi)
  {
    In Qa(Q_, "Q", NPY_DOUBLE, {-1, nq});
    const npy_intp n = Qa.n();
    if (n < 2)
      throw std::invalid_argument("a strip needs at least 2 configurations");
    check_q(Qa.d(), n, nq);
    double * rest = rest_of(rest_, n, P);
    Obs ob(sc, sr, ca, cab, cinv, cr, cperp, bc, bR, bh, hu);
    const MotionIn mi(velocity, turn_lo, turn_hi, speed, ob.N);
    const TaskIn task(task_cols, targets, n, nq);
    evaluate(Qa.d(), n, rest, ob, mi, speed, horizon, task.c, task.m, task.t);
    const Evaluation & e = ev;
    return nb::make_tuple(
      copy_out({n, P, 3}, NPY_DOUBLE, e.x.data()),
      copy_out({n, nj + 1, 3, 3}, NPY_DOUBLE, e.R.data()),
      copy_out({n, nj + 1, 3}, NPY_DOUBLE, e.o.data()),
      copy_out({n, nj, 3}, NPY_DOUBLE, e.ax.data()),
      copy_out({n, P}, NPY_DOUBLE, e.dist.data()), copy_out({n, P}, NPY_DOUBLE, e.hdist.data()),
      copy_out({n, P}, NPY_BOOL, e.human.data()), copy_out({n, P, 3}, NPY_DOUBLE, e.fext.data()),
      copy_out({n, P}, NPY_DOUBLE, e.pot.data()), copy_out({n - 1, P}, NPY_DOUBLE, e.steps.data()),
      copy_out({n - 1, P}, NPY_DOUBLE, e.gaps.data()), copy_out({n}, NPY_BOOL, e.incol.data()),
      copy_out({n - 1}, NPY_BOOL, e.broken.data()), copy_out({n - 1}, NPY_DOUBLE, e.seg.data()),
      copy_out({n, nq}, NPY_DOUBLE, e.dq.data()), e.pairs, e.min_clear, e.min_clear_h, e.length,
      !e.any_col && e.n_broken == 0, copy_out({n - 1}, NPY_BOOL, e.need.data()),
      copy_out({std::max<npy_intp>(n - 2, 0)}, NPY_BOOL, e.crowded.data()), e.any_col,
      e.any_need, e.any_crowded, e.n_broken, copy_out({n, nq}, NPY_DOUBLE, e.Qn.data()), e.moved);
  }

  // chord_targets (strip.py): each free run of the n configurations Q on the chord between its
  // anchors (anchored (n,); the ends always are), S^j = Σ_{i<j} max_P rest^i, into out (n, nq)
  void chord_targets(const double * Q, npy_intp n, const double * rest, const char * anchored,
                     double * out) const
  {
    std::vector<double> S((size_t)n, 0.0);
    for (npy_intp j = 0; j + 1 < n; ++j)
    {
      double mx = -kInf;
      for (int i = 0; i < P; ++i)
        mx = std::max(mx, rest[j * P + i]);
      S[j + 1] = S[j] + mx;
    }
    npy_intp lo = 0;
    for (npy_intp j = 0; j < n; ++j)
    {
      const bool a = anchored[j] || j == 0 || j == n - 1;
      if (a)
        lo = j;
      npy_intp hi = lo + 1;  // the next anchor after lo (lo itself after the last)
      while (hi < n - 1 && !anchored[hi])
        ++hi;
      hi = std::min(hi, n - 1);
      const double * ql = Q + lo * nq;
      const double * qh = Q + hi * nq;
      double * o = out + j * nq;
      if (a)
      {
        std::copy(Q + j * nq, Q + (j + 1) * nq, o);
        continue;
      }
      const double span = S[hi] - S[lo];
      const double f = span > 1e-12 ? (S[j] - S[lo]) / span : 0.0;
      for (int k = 0; k < nq; ++k)
        o[k] = ql[k] + f * (qh[k] - ql[k]);
    }
  }

  // strip_clearance's distances (no forces) of configurations Q (n, nq) against the obstacles,
  // capped at d_cap (m), into dist, hdist, human (n, P). With start (nq,) and mi.vel,
  // configuration j meets obstacle k where it will be when the robot, leaving start now, gets
  // there at the earliest, t_j = min(max_i |p_i(q_j) − p_i(start)| / speed, horizon)
  // (reflected at the turning points as in evaluate).
  void clearance_of(const double * Q, npy_intp n, const double * start, const Obs & ob,
                    const MotionIn & mi, double speed, double horizon, double d_cap,
                    double * dist, double * hdist, npy_bool * human)
  {
    std::vector<double> xs((size_t)(n * P * 3)), Rs((size_t)(9 * (nj + 1))),
      os((size_t)(3 * (nj + 1))), axs((size_t)(3 * nj)), tj((size_t)n, 0.0);
    gc.resize((size_t)(n * G * 3));
    for (npy_intp j = 0; j < n; ++j)
      forward(Q + j * nq, Rs.data(), os.data(), axs.data(), &xs[j * 3 * P], &gc[j * 3 * G]);
    Motion mo;
    if (start && mi.vel)
    {
      std::vector<double> p0((size_t)(3 * P)), g0((size_t)(3 * G));
      forward(start, Rs.data(), os.data(), axs.data(), p0.data(), g0.data());
      for (npy_intp j = 0; j < n; ++j)
      {
        double far_ = -kInf;
        for (int i = 0; i < P; ++i)
        {
          const double * a = &xs[3 * (j * P + i)];
          const double e0 = a[0] - p0[3 * i], e1 = a[1] - p0[3 * i + 1], e2 = a[2] - p0[3 * i + 2];
          far_ = std::max(far_, std::sqrt(e0 * e0 + e1 * e1 + e2 * e2));
        }
        tj[j] = std::min(far_ / speed, horizon);
      }
      mo.vel = mi.vel, mo.tlo = mi.tlo, mo.thi = mi.thi, mo.tj = tj.data();
    }
    clearance_pass(n, xs.data(), ob, mo, d_cap, nullptr, dist, hdist, human, nullptr, nullptr);
  }

  // ElasticStrip.is_free of every configuration of Q (n, nq) at margin m (m; d_min_human from
  // people): all of them free (with start and mi.vel, met where the obstacles will be)
  bool all_free(const double * Q, npy_intp n, const double * start, const Obs & ob,
                const MotionIn & mi, double speed, double horizon, double m)
  {
    bool has_h = false;
    for (npy_intp k = 0; k < ob.N; ++k)
      has_h = has_h || ob.hu.b()[k];
    const double cap = has_h ? std::max(m, d_min_human) : m;
    std::vector<double> d((size_t)(n * P)), hd((size_t)(n * P));
    std::vector<npy_bool> h((size_t)(n * P));
    clearance_of(Q, n, start, ob, mi, speed, horizon, cap + 1e-9, d.data(), hd.data(), h.data());
    const double mh = std::max(m, d_min_human);
    for (npy_intp k = 0; k < n * P; ++k)
      if (!(d[k] >= m) || (has_h && !(hd[k] >= mh)))
        return false;
    return true;
  }

  // The constants of the whole update (StripParams): straighten (fraction per update),
  // shortcut_margin (m), max_configs, horizon (m, along the strip), active (nq,) bool.
  void configure_update(double straighten_, double shortcut_margin_, long max_configs_,
                        double horizon_, nb::handle active_)
  {
    straighten = straighten_, shortcut_margin = shortcut_margin_, max_configs = max_configs_;
    along_horizon = horizon_;
    In a(active_, "active", NPY_BOOL, {nq});
    active.assign(a.b(), a.b() + nq);
  }

  // A whole ElasticStrip.update after the first (strip.py, the reference): evaluate(), then
  // _straighten (with the chord check of _chord_free when check_chord), the failures
  // "collision" and "tunnel_broken" (codes 1, 2) and the insertion or removal of configurations
  // (_insert, _remove; JointTask targets interpolated at midpoints). Returns the next Q, rest and
  // targets (new arrays when the structure changed) and what the status and messages need.
  nb::tuple update_strip(nb::handle Q_, nb::handle rest_, nb::handle targets_, nb::handle sc,
                         nb::handle sr, nb::handle ca, nb::handle cab, nb::handle cinv,
                         nb::handle cr, nb::handle cperp, nb::handle bc, nb::handle bR,
                         nb::handle bh, nb::handle hu, nb::handle task_cols,
                         nb::handle velocity, double speed, double horizon, nb::handle turn_lo,
                         nb::handle turn_hi, bool check_chord)
  {
    In Qa(Q_, "Q", NPY_DOUBLE, {-1, nq});
    const npy_intp n = Qa.n();
    if (n < 2)
      throw std::invalid_argument("a strip needs at least 2 configurations");
    check_q(Qa.d(), n, nq);
    double * rest = rest_of(rest_, n, P);
    Obs ob(sc, sr, ca, cab, cinv, cr, cperp, bc, bR, bh, hu);
    const MotionIn mi(velocity, turn_lo, turn_hi, speed, ob.N);
    const TaskIn task(task_cols, targets_, n, nq);
    evaluate(Qa.d(), n, rest, ob, mi, speed, horizon, task.c, task.m, task.t);
    Evaluation & e = ev;
    double * Qn = e.Qn.data();
    double moved = e.moved;

    // _straighten: configurations out of every influence zone (all of them when the chord to
    // the goal is free) move the fraction `straighten` towards the chord between the held ones
    bool chord_checked = false, chord_free = false;
    if (straighten > 0.0 && n >= 3)
    {
      std::vector<char> fr((size_t)n, 1);
      bool inner_free = true;
      for (npy_intp j = 0; j < n; ++j)
      {
        for (int i = 0; i < P; ++i)
          if (e.pot[j * P + i] > 0.0)
          {
            fr[j] = 0;
            break;
          }
        if (j > 0 && j + 1 < n)
          inner_free = inner_free && fr[j];
      }
      if (shortcut_margin > 0.0 && !inner_free && check_chord)
      {
        std::vector<char> ends((size_t)n, 0);
        std::vector<double> chord((size_t)(n * nq));
        chord_targets(Qn, n, rest, ends.data(), chord.data());
        chord_checked = true;
        chord_free = all_free(chord.data(), n, Qn, ob, mi, speed, horizon, shortcut_margin);
        if (chord_free)
          std::fill(fr.begin(), fr.end(), 1);
      }
      fr[0] = fr[n - 1] = 0;
      bool any_free = false;
      for (npy_intp j = 0; j < n; ++j)
        any_free = any_free || fr[j];
      if (any_free)
      {
        std::vector<char> anchored((size_t)n), hold((size_t)nq, 0);
        for (npy_intp j = 0; j < n; ++j)
          anchored[j] = !fr[j];
        for (int k = 0; k < nq; ++k)
          hold[k] = !active[k];
        for (npy_intp c = 0; c < task.m; ++c)
          hold[task.c[c]] = 1;
        std::vector<double> target((size_t)(n * nq));
        chord_targets(Qn, n, rest, anchored.data(), target.data());
        double most = 0.0;
        for (npy_intp j = 0; j < n; ++j)
          for (int k = 0; k < nq; ++k)
          {
            const npy_intp jk = j * nq + k;
            const double c = (fr[j] && !hold[k]) ? straighten * (target[jk] - Qn[jk]) : 0.0;
            const double d = e.dq[jk];
            const double lim = std::max(max_step[k], std::abs(d));
            const double tot = std::min(std::max(d + c, -lim), lim);
            Qn[jk] = Qn[jk] + (tot - d);
            most = std::max(most, std::abs(tot));
          }
        moved = std::max(moved, most);
      }
    }

    // failures: a configuration too close within the horizon, a gap insertion cannot close
    std::vector<double> along((size_t)n, 0.0);
    for (npy_intp j = 1; j < n; ++j)
      along[j] = along[j - 1] + e.seg[j - 1];
    int failure = 0;
    if (e.any_col)
      for (npy_intp j = 0; j < n; ++j)
        if (e.incol[j] && along[j] <= along_horizon)
          failure = 1;
    std::vector<npy_intp> idx;
    npy_intp removed = -1;
    if (!failure && e.any_need)
    {
      for (npy_intp j = 0; j + 1 < n; ++j)
        if (e.need[j])
          idx.push_back(j);
      const npy_intp room = (npy_intp)max_configs - n;
      if (room < (npy_intp)idx.size())
      {
        bool near_gap = false;
        for (npy_intp j = 0; j + 1 < n; ++j)
          near_gap = near_gap || (e.broken[j] && along[j] <= along_horizon);
        if (near_gap && room <= 0)
          failure = 2, idx.clear();
        else
          idx.resize((size_t)std::max<npy_intp>(room, 0));
      }
    }
    else if (!failure && n > 3 && e.any_crowded)  // does skipping j keep j−1 and j+1 connected?
      for (npy_intp c = 0; c + 2 < n && removed < 0; ++c)
      {
        if (!e.crowded[c])
          continue;
        bool ok = true;
        for (int i = 0; i < P && ok; ++i)
        {
          const double * a = &e.x[3 * (c * P + i)];
          const double * b = &e.x[3 * ((c + 2) * P + i)];
          const double e0 = b[0] - a[0], e1 = b[1] - a[1], e2 = b[2] - a[2];
          const double gap = std::sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                             - (std::max(e.dist[(c + 2) * P + i], 0.0)
                                + std::max(e.dist[c * P + i], 0.0));
          ok = gap <= 0.0;
        }
        if (ok)
          removed = c + 1;
      }

    // the next configurations, rest lengths and targets
    nb::object a_Q, a_rest = nb::borrow(rest_), a_tg = nb::borrow(targets_);
    const npy_intp m = task.m;
    if (!idx.empty())  // _insert: the midpoint of each segment in idx, its rest length halved
    {
      const npy_intp n2 = n + (npy_intp)idx.size();
      double *q2, *r2, *t2 = nullptr;
      a_Q = out({n2, nq}, NPY_DOUBLE, q2);
      a_rest = out({n2 - 1, P}, NPY_DOUBLE, r2);
      if (task.c)
        a_tg = out({n2, m}, NPY_DOUBLE, t2);
      size_t s = 0;
      for (npy_intp j = 0; j < n; ++j)
      {
        std::copy(Qn + j * nq, Qn + (j + 1) * nq, q2);
        q2 += nq;
        if (t2)
          std::copy(task.t + j * m, task.t + (j + 1) * m, t2), t2 += m;
        if (j + 1 == n)
          break;
        const bool split = s < idx.size() && idx[s] == j;
        if (!split)
        {
          std::copy(rest + j * P, rest + (j + 1) * P, r2);
          r2 += P;
          continue;
        }
        ++s;
        for (int k = 0; k < nq; ++k)
          q2[k] = 0.5 * (Qn[j * nq + k] + Qn[(j + 1) * nq + k]);
        q2 += nq;
        if (t2)
        {
          for (npy_intp c = 0; c < m; ++c)
            t2[c] = 0.5 * (task.t[j * m + c] + task.t[(j + 1) * m + c]);
          t2 += m;
        }
        for (int i = 0; i < P; ++i)
          r2[i] = r2[P + i] = 0.5 * rest[j * P + i];
        r2 += 2 * P;
      }
    }
    else if (removed > 0)  // _remove: configuration j goes, its two rest lengths are added
    {
      const npy_intp j = removed;
      double *q2, *r2, *t2 = nullptr;
      a_Q = out({n - 1, nq}, NPY_DOUBLE, q2);
      a_rest = out({n - 2, P}, NPY_DOUBLE, r2);
      if (task.c)
        a_tg = out({n - 1, m}, NPY_DOUBLE, t2);
      for (npy_intp r = 0, w = 0; r < n; ++r)
        if (r != j)
        {
          std::copy(Qn + r * nq, Qn + (r + 1) * nq, q2 + w * nq);
          if (t2)
            std::copy(task.t + r * m, task.t + (r + 1) * m, t2 + w * m);
          ++w;
        }
      for (npy_intp s = 0, w = 0; s + 1 < n; ++s)
      {
        if (s == j)
          continue;
        for (int i = 0; i < P; ++i)
          r2[w * P + i] = s == j - 1 ? rest[s * P + i] + rest[(s + 1) * P + i] : rest[s * P + i];
        ++w;
      }
    }
    else
      a_Q = copy_out({n, nq}, NPY_DOUBLE, Qn);
    return nb::make_tuple(
      a_Q, a_rest, a_tg, copy_out({n, P}, NPY_DOUBLE, e.dist.data()),
      copy_out({n, P, 3}, NPY_DOUBLE, e.fext.data()), copy_out({n, P}, NPY_DOUBLE, e.pot.data()),
      copy_out({n, P}, NPY_BOOL, e.human.data()), copy_out({n, P}, NPY_DOUBLE, e.hdist.data()),
      e.pairs, copy_out({n - 1, P}, NPY_DOUBLE, e.gaps.data()),
      copy_out({n}, NPY_BOOL, e.incol.data()), copy_out({n - 1}, NPY_BOOL, e.broken.data()),
      copy_out({n - 1}, NPY_DOUBLE, e.seg.data()), e.min_clear, e.min_clear_h, e.length,
      e.n_broken, moved, e.any_col, failure, (long)idx.size(), removed > 0 ? 1L : 0L,
      chord_checked, chord_free);
  }

  // ElasticStrip.is_free's clearance (strip_clearance's distances, no forces): configurations Q
  // (n, nq) against the obstacles, capped at d_cap (m); with start (nq,), speed > 0 and velocity
  // (N, 3), met where the obstacles will be (clearance_of). Returns (distance, human_distance),
  // (n, P).
  nb::tuple clearance(nb::handle Q_, nb::handle start_, double speed, double horizon,
                      double d_cap, nb::handle sc, nb::handle sr, nb::handle ca, nb::handle cab,
                      nb::handle cinv, nb::handle cr, nb::handle cperp, nb::handle bc,
                      nb::handle bR, nb::handle bh, nb::handle hu, nb::handle velocity,
                      nb::handle turn_lo, nb::handle turn_hi)
  {
    In Qa(Q_, "Q", NPY_DOUBLE, {-1, nq});
    const npy_intp n = Qa.n();
    check_q(Qa.d(), n, nq);
    Obs ob(sc, sr, ca, cab, cinv, cr, cperp, bc, bR, bh, hu);
    const MotionIn mi(start_.is_none() ? nb::none() : velocity, turn_lo, turn_hi, speed, ob.N);
    std::unique_ptr<In> st;
    if (mi.vel)
    {
      st = std::make_unique<In>(start_, "start", NPY_DOUBLE, std::initializer_list<npy_intp>{nq});
      for (int k = 0; k < nq; ++k)
        if (!std::isfinite(st->d()[k]))
          throw std::invalid_argument("start has non-finite entries");
    }
    double *dist, *hdist;
    npy_bool * human;
    nb::object a_d = out({n, P}, NPY_DOUBLE, dist);
    nb::object a_hd = out({n, P}, NPY_DOUBLE, hdist);
    nb::object a_h = out({n, P}, NPY_BOOL, human);
    clearance_of(Qa.d(), n, st ? st->d() : nullptr, ob, mi, speed, horizon, d_cap, dist, hdist,
                 human);
    return nb::make_tuple(a_d, a_hd);
  }
};

}  // namespace

NB_MODULE(_strips, m)
{
  if (PyArray_ImportNumPyAPI() < 0)
    throw nb::python_error();
  m.doc() = "opspace compiled elastic-strip update (see opspace.strips.compiled)";
  nb::class_<Strip>(m, "Strip", "the constant tree and parameters of one elastic strip")
    .def(nb::init<nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, int,
                  nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle>(),
         nb::arg("parent"), nb::arg("R_place"), nb::arg("t_place"), nb::arg("revolute"),
         nb::arg("axis_local"), nb::arg("idx_q"), nb::arg("nq"), nb::arg("point_elem"),
         nb::arg("point_local"), nb::arg("radii"), nb::arg("group_lo"), nb::arg("group_hi"),
         nb::arg("group_mid"), nb::arg("group_radius"))
    .def("configure", &Strip::configure, nb::arg("k_c"), nb::arg("k_r"), nb::arg("d0"),
         nb::arg("d0_human"), nb::arg("d_min"), nb::arg("d_min_human"), nb::arg("spacing"),
         nb::arg("step"), nb::arg("move_start"), nb::arg("Winv"), nb::arg("max_step"),
         nb::arg("c_posture"), nb::arg("q_posture").none(), nb::arg("posture_mask").none())
    .def("update", &Strip::update, nb::arg("Q"), nb::arg("rest"), nb::arg("sphere_centres"),
         nb::arg("sphere_radii"), nb::arg("capsule_a"), nb::arg("capsule_axis"),
         nb::arg("capsule_inv_l2"), nb::arg("capsule_radii"), nb::arg("capsule_perp"),
         nb::arg("box_centres"), nb::arg("box_rotations"), nb::arg("box_half_sizes"),
         nb::arg("human"), nb::arg("task_cols").none(), nb::arg("targets").none(),
         nb::arg("velocity").none(), nb::arg("speed"), nb::arg("horizon"),
         nb::arg("turn_lo").none() = nb::none(), nb::arg("turn_hi").none() = nb::none())
    .def("configure_update", &Strip::configure_update, nb::arg("straighten"),
         nb::arg("shortcut_margin"), nb::arg("max_configs"), nb::arg("horizon"),
         nb::arg("active"))
    .def("update_strip", &Strip::update_strip, nb::arg("Q"), nb::arg("rest"),
         nb::arg("targets").none(), nb::arg("sphere_centres"), nb::arg("sphere_radii"),
         nb::arg("capsule_a"), nb::arg("capsule_axis"), nb::arg("capsule_inv_l2"),
         nb::arg("capsule_radii"), nb::arg("capsule_perp"), nb::arg("box_centres"),
         nb::arg("box_rotations"), nb::arg("box_half_sizes"), nb::arg("human"),
         nb::arg("task_cols").none(), nb::arg("velocity").none(), nb::arg("speed"),
         nb::arg("horizon"), nb::arg("turn_lo").none(), nb::arg("turn_hi").none(),
         nb::arg("check_chord"))
    .def("clearance", &Strip::clearance, nb::arg("Q"), nb::arg("start").none(),
         nb::arg("speed"), nb::arg("horizon"), nb::arg("d_cap"), nb::arg("sphere_centres"),
         nb::arg("sphere_radii"), nb::arg("capsule_a"), nb::arg("capsule_axis"),
         nb::arg("capsule_inv_l2"), nb::arg("capsule_radii"), nb::arg("capsule_perp"),
         nb::arg("box_centres"), nb::arg("box_rotations"), nb::arg("box_half_sizes"),
         nb::arg("human"), nb::arg("velocity").none(), nb::arg("turn_lo").none(),
         nb::arg("turn_hi").none());
}
