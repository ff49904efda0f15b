// opspace._kernel — the compiled operational-space kernel (one translation unit).
//
// A C++ transcription of the readable numpy reference: RobotData.update and its accessors
// (src/opspace/model.py), inverse_inertia_robust and task_space (src/opspace/dynamics.py),
// WholeBodyController.compute (src/opspace/control.py) as one call on a Plan of the task
// hierarchy, with the (J, J̇ q̇, F*) of the frame, pointing and stacked tasks (src/opspace/tasks)
// and the gradients of the posture behaviours, humanoid ones included (nominal posture, joint
// limits, base/arm coordination, capsule self-collision, upright torso, gaze:
// src/opspace/behaviors). Same formulas; it only removes the cost of many small numpy calls.
// Python side: src/opspace/_fast.py.
//
// Pinocchio objects cannot cross from eigenpy/boost.python to nanobind, so the kernel builds its
// own pinocchio::Model from the same MJCF file (same parser of the same libpinocchio as the `pin`
// package) and takes the armature from Python (which reads it with MuJoCo).
//
// Arrays: inputs are float64 numpy arrays (anything else is converted by numpy); outputs are fresh
// C-ordered numpy arrays made with the NumPy C API (nanobind's generic ndarray export costs ~0.3 µs
// per array, more than most of the arithmetic here), or read-only views of the kernel's buffers.

#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <pinocchio/parsers/mjcf.hpp>

#include <pinocchio/algorithm/cholesky.hpp>
#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/spatial/explog.hpp>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace nb = nanobind;
namespace pin = pinocchio;

using Index = Eigen::Index;
using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec = Eigen::VectorXd;
using Vec6 = Eigen::Matrix<double, 6, 1>;

namespace {

// ------------------------------------------------------------------------------ numpy arrays
// A float64, C-contiguous view of an array argument with min_ndim..max_ndim dimensions. float64
// C-ordered numpy arrays are used in place; numpy converts anything else (lists, ints, strides).
struct Arr
{
  nb::object ref;
  const double * p = nullptr;
  Index rows = 1, cols = 1, size = 1;

  Arr(nb::handle h, const char * name, int min_ndim = 1, int max_ndim = 1)
  {
    PyObject * o = h.ptr();
    auto * a = reinterpret_cast<PyArrayObject *>(o);
    if (
      PyArray_Check(o) && PyArray_TYPE(a) == NPY_DOUBLE && PyArray_IS_C_CONTIGUOUS(a)
      && PyArray_NDIM(a) >= min_ndim && PyArray_NDIM(a) <= max_ndim)
      ref = nb::borrow(h);
    else
    {
      PyObject * c = PyArray_FromAny(
        o, PyArray_DescrFromType(NPY_DOUBLE), min_ndim, max_ndim,
        NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED, nullptr);
      if (!c)
      {
        PyErr_Clear();
        throw std::invalid_argument(
          std::string(name) + " must be a float array with " + std::to_string(min_ndim) + ".."
          + std::to_string(max_ndim) + " dimensions");
      }
      ref = nb::steal(c);
      a = reinterpret_cast<PyArrayObject *>(c);
    }
    p = static_cast<const double *>(PyArray_DATA(a));
    const int nd = PyArray_NDIM(a);
    rows = nd >= 1 ? (Index)PyArray_DIM(a, 0) : 1;
    cols = nd >= 2 ? (Index)PyArray_DIM(a, 1) : 1;
    size = (Index)PyArray_SIZE(a);
  }
  Eigen::Map<const Vec> vec() const { return {p, size}; }
  Eigen::Map<const RowMat> mat() const { return {p, rows, cols}; }
};

// An int64 index vector argument (converted by numpy if needed).
struct IdxArr
{
  nb::object ref;
  const int64_t * p = nullptr;
  Index size = 0;

  IdxArr(nb::handle h, const char * name)
  {
    PyObject * c = PyArray_FromAny(
      h.ptr(), PyArray_DescrFromType(NPY_INT64), 1, 1, NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED,
      nullptr);
    if (!c)
    {
      PyErr_Clear();
      throw std::invalid_argument(std::string(name) + " must be a 1-D integer array");
    }
    ref = nb::steal(c);
    auto * a = reinterpret_cast<PyArrayObject *>(c);
    p = static_cast<const int64_t *>(PyArray_DATA(a));
    size = (Index)PyArray_SIZE(a);
  }
};

// A fresh float64 C-ordered array: 1-D (rows,) when cols < 0, else (rows, cols).
nb::object np_empty(Index rows, Index cols, double *& data)
{
  npy_intp dims[2] = {(npy_intp)rows, (npy_intp)cols};
  PyObject * a = PyArray_SimpleNew(cols < 0 ? 1 : 2, dims, NPY_DOUBLE);
  if (!a)
    throw nb::python_error();
  data = static_cast<double *>(PyArray_DATA(reinterpret_cast<PyArrayObject *>(a)));
  return nb::steal(a);
}

template<class Derived>
nb::object np_matrix(const Eigen::MatrixBase<Derived> & m)
{
  double * p;
  nb::object a = np_empty(m.rows(), m.cols(), p);
  Eigen::Map<RowMat>(p, m.rows(), m.cols()) = m;
  return a;
}

template<class Derived>
nb::object np_vector(const Eigen::MatrixBase<Derived> & v)
{
  double * p;
  nb::object a = np_empty(v.size(), -1, p);
  Eigen::Map<Vec>(p, v.size()) = v;
  return a;
}

// A read-only array viewing `data` (C order), keeping `owner` alive.
nb::object np_view(const double * data, Index rows, Index cols, nb::handle owner)
{
  npy_intp dims[2] = {(npy_intp)rows, (npy_intp)cols};
  PyObject * a = PyArray_New(
    &PyArray_Type, cols < 0 ? 1 : 2, dims, NPY_DOUBLE, nullptr, const_cast<double *>(data), 0,
    NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED, nullptr);
  if (!a)
    throw nb::python_error();
  if (PyArray_SetBaseObject(reinterpret_cast<PyArrayObject *>(a), owner.inc_ref().ptr()) < 0)
  {
    Py_DECREF(a);
    throw nb::python_error();
  }
  return nb::steal(a);
}

void check_size(Index got, Index want, const char * name)
{
  if (got != want)
    throw std::invalid_argument(
      std::string(name) + " must have length " + std::to_string(want) + ", got "
      + std::to_string(got));
}

// A finite state vector, as opspace._validate.finite_vector (ValueError; _fast makes it a
// StateError with the reference's message).
void check_finite(const Eigen::Ref<const Vec> & x, const char * name)
{
  if (std::isfinite(x.sum()))
    return;
  for (Index i = 0; i < x.size(); ++i)
    if (!std::isfinite(x[i]))
      throw std::invalid_argument(std::string(name) + " has non-finite entries");
}

// ------------------------------------------------------------------------------ Λ, robustly
// opspace.dynamics.inverse_inertia_robust on reused buffers. With D = diag(s_ref)^(-1/2) and
// D Λ⁻¹ D = U diag(s) Uᵀ (s ascending), keep the directions with s_i ≥ rcond and return
// Λ = D U_k diag(1/s_k) U_kᵀ D, the rank k and (on request) the dropped directions D U_dropped
// with unit columns. Implementation notes:
// - when S − rcond·I is positive definite (one Cholesky: every s_i > rcond, the usual,
//   non-singular case) nothing is dropped and Λ = D S⁻¹ D by a second Cholesky, without the
//   eigendecomposition (~10× slower at 6 × 6);
// - s_i ≤ 0 is never inverted (only possible when rcond ≤ 0, where the reference divides by ~0);
// - a task coordinate with s_ref,i = 0 exactly (a zero row of J: the frame cannot move along it)
//   gets exactly zero rows and columns in Λ. That is the reference's value in exact arithmetic
//   (S has a zero row, so every kept eigenvector is 0 there); in floating point the reference
//   returns the eigenvectors' round-off there, amplified by 1/(1e-12 d_max) (~1e-5), which also
//   reaches F = Λ (…) and the torques.
struct RobustInverse
{
  Eigen::SelfAdjointEigenSolver<Mat> eig;
  Eigen::LLT<Mat> llt;
  Vec d, dinv, w, s_;
  Eigen::Array<bool, Eigen::Dynamic, 1> dead;
  Mat S, T, Lambda, W, dropped;
  int rank = 0;

  void compute(const Mat & Li, double rcond, const Vec * scale, bool want_dropped)
  {
    const Index m = Li.rows();
    if (scale)
      d = scale->cwiseSqrt();
    else
      d = Li.diagonal().cwiseSqrt();
    const double dmax = m ? d.maxCoeff<Eigen::PropagateNaN>() : 0.0;
    if (!std::isfinite(dmax) || dmax <= 0.0)
    {
      Lambda.setZero(m, m);
      dropped.setIdentity(m, m);
      rank = 0;
      return;
    }
    dead = (d.array() == 0.0);
    d = d.cwiseMax(1e-12 * dmax);
    dinv = d.cwiseInverse();
    S.noalias() = dinv.asDiagonal() * Li * dinv.asDiagonal();
    if (rcond > 0.0)
    {
      T = S;
      T.diagonal().array() -= rcond;
      llt.compute(T);
      if (llt.info() == Eigen::Success)
      {
        llt.compute(S);
        Lambda.setIdentity(m, m);
        llt.solveInPlace(Lambda);
        Lambda = dinv.asDiagonal() * Lambda * dinv.asDiagonal();
        rank = (int)m;
        dropped.resize(m, 0);
        return;
      }
    }
    // Eigen-decompose S + I (same eigenvectors, eigenvalues + 1): Eigen's QL iteration deflates
    // relative to |diagonal|, so a cluster of near-zero eigenvalues (every null-space level) costs
    // it many more sweeps than the same cluster at 1; the absolute accuracy, eps · ‖S‖, is the same.
    T = S;
    T.diagonal().array() += 1.0;
    eig.compute(T);
    s_ = eig.eigenvalues().array() - 1.0;
    const Vec & s = s_;
    // s is ascending, so the kept directions are the last `rank` ones.
    rank = 0;
    for (Index i = 0; i < m; ++i)
      rank += (s[i] >= rcond && s[i] > 0.0);
    const Index k = rank, nd = m - k;
    W.noalias() = dinv.asDiagonal() * eig.eigenvectors().rightCols(k);
    for (Index i = 0; i < m; ++i)
      if (dead[i])
        W.row(i).setZero();
    w = s.tail(k).cwiseInverse();
    Lambda.noalias() = W * w.asDiagonal() * W.transpose();
    if (want_dropped)
    {
      dropped.noalias() = dinv.asDiagonal() * eig.eigenvectors().leftCols(nd);
      for (Index j = 0; j < nd; ++j)
        dropped.col(j).normalize();
    }
  }
};

// Buffers of one priority level, kept across cycles (sizes settle after the first one).
struct LevelWork
{
  RowMat J, Jp, JpMinv, JMinv, JbarT;
  Mat Li;
  Vec jdv, Fs, torque, scale, rhs, F, tau; // J̇ q̇, F*, Γ_posture (a posture level), …
  Index m = 0;
  bool identity = false; // J = I: a joint-space level
  RobustInverse inv;
};

} // namespace

// ------------------------------------------------------------------------------ the model
// The constant part: a pinocchio::Model from the MJCF file, shared by the Kernels of a robot.
struct KernelModel
{
  pin::Model model;

  KernelModel(const std::string & mjcf_path, nb::handle armature)
  {
    pin::mjcf::buildModel(mjcf_path, model);
    const Arr arm(armature, "armature");
    check_size(arm.size, model.nv, "armature");
    model.armature = arm.vec();
  }

  std::vector<std::string> frame_names() const
  {
    std::vector<std::string> names;
    for (const auto & f : model.frames)
      names.push_back(f.name);
    return names;
  }
};

// ------------------------------------------------------------------------------ the plan
// A controller's task hierarchy, described once by opspace._fast (Plan) and evaluated every cycle
// by Kernel::cycle: the tasks' and behaviours' targets and gains are read from their Python
// objects each cycle (attributes, as set_target leaves them), their constant geometry (frame ids,
// capsules, joint indices) once. Tasks the kernel does not know run their own compute().
namespace {

PyObject * intern(const char * s) { return PyUnicode_InternFromString(s); } // never released
PyObject * const S_x_d = intern("x_d"), * const S_xd_d = intern("xd_d"),
                 * const S_xdd_d = intern("xdd_d"), * const S_kp = intern("kp"),
                 * const S_kv = intern("kv"), * const S_R_d = intern("R_d"),
                 * const S_w_d = intern("w_d"), * const S_wd_d = intern("wd_d"),
                 * const S_error = intern("error"), * const S_point = intern("point"),
                 * const S_velocity = intern("velocity"), * const S_direction = intern("direction"),
                 * const S_angle = intern("angle"), * const S_torque = intern("torque"),
                 * const S_q_nominal = intern("q_nominal"), * const S_stiffness = intern("stiffness"),
                 * const S_upper_on = intern("upper_on"), * const S_lower_on = intern("lower_on"),
                 * const S_u = intern("u"), * const S_r_nominal = intern("r_nominal"),
                 * const S_h_nominal = intern("h_nominal"), * const S_K_base = intern("K_base"),
                 * const S_K_heading = intern("K_heading"), * const S_K = intern("K"),
                 * const S_target = intern("target"), * const S_up = intern("up"),
                 * const S_d0 = intern("d0"), * const S_name = intern("name");

nb::object get(nb::handle o, PyObject * name)
{
  PyObject * r = PyObject_GetAttr(o.ptr(), name);
  if (!r)
    throw nb::python_error();
  return nb::steal(r);
}

void set(nb::handle o, PyObject * name, const nb::object & value)
{
  if (PyObject_SetAttr(o.ptr(), name, value.ptr()) < 0)
    throw nb::python_error();
}

double get_double(nb::handle o, PyObject * name)
{
  nb::object r = get(o, name);
  const double x = PyFloat_AsDouble(r.ptr());
  if (x == -1.0 && PyErr_Occurred())
    throw nb::python_error();
  return x;
}

Eigen::Vector3d get_vec3(nb::handle o, PyObject * name, const char * what)
{
  const Arr a(get(o, name), what);
  check_size(a.size, 3, what);
  return Eigen::Vector3d(a.p[0], a.p[1], a.p[2]);
}

// A task part of a level: a frame task (position 0, orientation 1, pose 2), a pointing task, or a
// task the kernel does not know (its compute()).
struct Part
{
  enum Kind { Frame, Pointing, Python } kind = Python;
  nb::object task, pos, ori, compute;
  int fid = -1, which = 0, axis = 0, p0 = 1, p1 = 2;
  RowMat J;
  Vec jdv, F, e;
};

// A posture behaviour: its gradient ∇V (N·m) computed here, or by its own gradient(data).
struct Behaviour
{
  enum Kind { Nominal, Limits, Coordination, SelfCollision, Upright, Gaze, Python } kind = Python;
  nb::object obj, arm, gradient;
  int f0 = -1, f1 = -1, axis = 0;
  std::vector<int64_t> iq, iv;
  // SelfCollision: per capsule its frame and end points (frame coordinates, m); per pair the two
  // capsules, r_1 + r_2 and the bounding-sphere radii sum (m)
  std::vector<int> frames, pi, pj;
  std::vector<Eigen::Vector3d> a_local, b_local;
  Vec radius_sum, bound_sum;
};

struct Level
{
  bool posture = false, stack = false;
  nb::object task, hook; // hook: None or hook(F, Λ, sensors) -> F (unified motion/force)
  std::vector<Part> parts;
  std::vector<Behaviour> behaviours;
};

std::vector<int> int_list(nb::handle h, const char * what)
{
  const IdxArr a(h, what);
  return std::vector<int>(a.p, a.p + a.size);
}

std::vector<Eigen::Vector3d> points(nb::handle h, const char * what)
{
  const Arr a(h, what, 2, 2);
  if (a.cols != 3)
    throw std::invalid_argument(std::string(what) + " must be (G, 3)");
  std::vector<Eigen::Vector3d> out((size_t)a.rows);
  for (Index i = 0; i < a.rows; ++i)
    out[(size_t)i] = Eigen::Vector3d(a.p + 3 * i);
  return out;
}

Part make_part(nb::handle d)
{
  nb::sequence t = nb::borrow<nb::sequence>(d);
  const std::string kind = nb::cast<std::string>(t[0]);
  Part p;
  p.task = nb::borrow(t[1]);
  if (kind == "frame")
  {
    p.kind = Part::Frame;
    p.pos = nb::borrow(t[2]);
    p.ori = nb::borrow(t[3]);
    p.fid = nb::cast<int>(t[4]);
    p.which = nb::cast<int>(t[5]);
    if (p.which < 0 || p.which > 2)
      throw std::invalid_argument("frame part: which must be 0, 1 or 2");
  }
  else if (kind == "pointing")
  {
    p.kind = Part::Pointing;
    p.fid = nb::cast<int>(t[2]);
    p.axis = nb::cast<int>(t[3]);
    if (p.axis < 0 || p.axis > 2)
      throw std::invalid_argument("pointing part: axis must be 0, 1 or 2");
    p.p0 = p.axis == 0 ? 1 : 0;
    p.p1 = p.axis == 2 ? 1 : 2;
  }
  else if (kind == "python")
    p.compute = nb::borrow(t[2]);
  else
    throw std::invalid_argument("unknown part kind " + kind);
  return p;
}

Behaviour make_behaviour(nb::handle d)
{
  nb::sequence t = nb::borrow<nb::sequence>(d);
  const std::string kind = nb::cast<std::string>(t[0]);
  Behaviour b;
  b.obj = nb::borrow(t[1]);
  if (kind == "nominal")
    b.kind = Behaviour::Nominal;
  else if (kind == "limits")
  {
    b.kind = Behaviour::Limits;
    const IdxArr iq(t[2], "iq"), iv(t[3], "iv");
    if (iq.size != iv.size)
      throw std::invalid_argument("joint limits: iq and iv must have equal lengths");
    b.iq.assign(iq.p, iq.p + iq.size);
    b.iv.assign(iv.p, iv.p + iv.size);
  }
  else if (kind == "coordination")
  {
    b.kind = Behaviour::Coordination;
    b.arm = nb::borrow(t[2]);
    b.f0 = nb::cast<int>(t[3]);
    b.f1 = nb::cast<int>(t[4]);
  }
  else if (kind == "self_collision")
  {
    b.kind = Behaviour::SelfCollision;
    b.frames = int_list(t[2], "frames");
    b.a_local = points(t[3], "a_local");
    b.b_local = points(t[4], "b_local");
    b.pi = int_list(t[5], "i");
    b.pj = int_list(t[6], "j");
    const Arr rs(t[7], "radius_sum"), bs(t[8], "bound_sum");
    b.radius_sum = rs.vec();
    b.bound_sum = bs.vec();
    const size_t G = b.frames.size(), P = b.pi.size();
    if (b.a_local.size() != G || b.b_local.size() != G || b.pj.size() != P
        || (size_t)rs.size != P || (size_t)bs.size != P)
      throw std::invalid_argument("self-collision: inconsistent capsule/pair arrays");
    for (size_t p = 0; p < P; ++p)
      if (b.pi[p] < 0 || (size_t)b.pi[p] >= G || b.pj[p] < 0 || (size_t)b.pj[p] >= G)
        throw std::out_of_range("self-collision: capsule index out of range");
  }
  else if (kind == "upright" || kind == "gaze")
  {
    b.kind = kind == "upright" ? Behaviour::Upright : Behaviour::Gaze;
    b.f0 = nb::cast<int>(t[2]);
    b.axis = nb::cast<int>(t[3]);
    if (b.axis < 0 || b.axis > 2)
      throw std::invalid_argument("axis must be 0, 1 or 2");
  }
  else if (kind == "python")
    b.gradient = nb::borrow(t[2]);
  else
    throw std::invalid_argument("unknown behaviour kind " + kind);
  return b;
}

// Closest points of the segments [p1, q1], [p2, q2]: behaviors/humanoid.py
// segment_closest_points (Ericson 2005, §5.1.9) for one pair, branch for branch.
void segment_closest(const Eigen::Vector3d & p1, const Eigen::Vector3d & q1,
                     const Eigen::Vector3d & p2, const Eigen::Vector3d & q2, Eigen::Vector3d & c1,
                     Eigen::Vector3d & c2)
{
  constexpr double tiny = 1e-12;
  const Eigen::Vector3d d1 = q1 - p1, d2 = q2 - p2, r = p1 - p2;
  const double a = d1.dot(d1), e = d2.dot(d2), f = d2.dot(r), c = d1.dot(r), b = d1.dot(d2);
  const bool a_ok = a > tiny, e_ok = e > tiny;
  const double a_safe = a_ok ? a : 1.0, e_safe = e_ok ? e : 1.0;
  const double denom = a * e - b * b;
  auto clip = [](double x) { return std::min(1.0, std::max(0.0, x)); };
  double s = denom > tiny * std::max(a * e, tiny) ? clip((b * f - c * e) / (denom > 0 ? denom : 1.0))
                                                  : 0.0;
  double t = (b * s + f) / e_safe;
  if (t < 0.0)
    s = clip(-c / a_safe);
  else if (t > 1.0)
    s = clip((b - c) / a_safe);
  t = clip(t);
  if (!a_ok)
    s = 0.0;
  else if (!e_ok)
    s = clip(-c / a_safe);
  if (!e_ok)
    t = 0.0;
  else if (!a_ok)
    t = clip(f / e_safe);
  c1 = p1 + d1 * s;
  c2 = p2 + d2 * t;
}

} // namespace

// The hierarchy: levels in priority order; `watched` (owner, attribute, items) are the lists the
// plan was built from (controller.tasks, a stack's tasks, a posture's behaviours): when one
// changes the plan is stale and Kernel::cycle returns None (opspace._fast then rebuilds it).
struct Plan
{
  std::vector<Level> levels;
  bool last_posture = false;
  nb::object config_error;
  struct Watch
  {
    nb::object owner;
    PyObject * name;
    std::vector<PyObject *> items;
  };
  std::vector<Watch> watched;

  Plan(nb::sequence levels_desc, nb::sequence watch, bool last_is_posture, nb::handle error_type)
  : last_posture(last_is_posture)
  , config_error(nb::borrow(error_type))
  {
    for (nb::handle ld : levels_desc)
    {
      nb::sequence t = nb::borrow<nb::sequence>(ld);
      Level L;
      const std::string kind = nb::cast<std::string>(t[0]);
      L.task = nb::borrow(t[1]);
      L.hook = nb::borrow(t[2]);
      L.stack = nb::cast<bool>(t[4]);
      if (kind == "posture")
      {
        L.posture = true;
        for (nb::handle b : nb::borrow<nb::sequence>(t[3]))
          L.behaviours.push_back(make_behaviour(b));
      }
      else if (kind == "tasks")
      {
        for (nb::handle p : nb::borrow<nb::sequence>(t[3]))
          L.parts.push_back(make_part(p));
        if (L.parts.empty())
          throw std::invalid_argument("a level needs at least one task");
      }
      else
        throw std::invalid_argument("unknown level kind " + kind);
      levels.push_back(std::move(L));
    }
    for (nb::handle wd : watch)
    {
      nb::sequence t = nb::borrow<nb::sequence>(wd);
      Watch w{nb::borrow(t[0]), intern(nb::cast<std::string>(t[1]).c_str()), {}};
      for (nb::handle item : nb::borrow<nb::sequence>(t[2]))
        w.items.push_back(item.ptr());
      watched.push_back(std::move(w));
    }
  }

  // True while every watched list holds the same objects as when the plan was built.
  bool current() const
  {
    for (const Watch & w : watched)
    {
      if (!w.owner.is_valid())
        return false; // cleared by the garbage collector
      nb::object list = get(w.owner, w.name);
      PyObject * l = list.ptr();
      if (!PyList_Check(l) || (size_t)PyList_GET_SIZE(l) != w.items.size())
        return false;
      for (size_t i = 0; i < w.items.size(); ++i)
        if (PyList_GET_ITEM(l, (Py_ssize_t)i) != w.items[i])
          return false;
    }
    return true;
  }

  // Every Python object the plan holds (for the garbage collector: a plan refers to the
  // controller, whose attribute holds the plan).
  template<class F>
  void for_each_object(F && f)
  {
    f(config_error);
    for (Level & L : levels)
    {
      f(L.task);
      f(L.hook);
      for (Part & p : L.parts)
      {
        f(p.task);
        f(p.pos);
        f(p.ori);
        f(p.compute);
      }
      for (Behaviour & b : L.behaviours)
      {
        f(b.obj);
        f(b.arm);
        f(b.gradient);
      }
    }
    for (Watch & w : watched)
      f(w.owner);
  }

  [[noreturn]] void fail(nb::handle task, const std::string & what) const
  {
    const std::string name = nb::cast<std::string>(nb::str(get(task, S_name)));
    PyErr_SetString(config_error.ptr(), (name + ": " + what).c_str());
    throw nb::python_error();
  }
};

// ------------------------------------------------------------------------------ the kernel
// The per-state part (one per RobotData): pinocchio::Data and every work buffer.
class Kernel
{
public:
  explicit Kernel(const KernelModel & km)
  : model_(km.model)
  , data_(model_)
  {
    const Index nv = model_.nv;
    q_ = pin::neutral(model_);
    v_.setZero(nv);
    b_.setZero(nv);
    acc_.setZero(nv);
    Gamma_.setZero(nv);
    tmp_.setZero(nv);
    I_.setIdentity(nv, nv);
    J6_.setZero(6, nv);
    Jb_.setZero(6, nv);
    D3_.setZero(3, nv);
    H3_.setZero(3, nv);
    compute();
  }

  int nq() const { return model_.nq; }
  int nv() const { return model_.nv; }

  // RobotData.update. q and v must be float64 numpy arrays (TypeError otherwise: _fast then
  // validates and converts them as the reference does).
  void update(nb::handle q, nb::handle v)
  {
    if (!is_float64(q) || !is_float64(v))
      throw nb::type_error("q and v must be float64 numpy arrays");
    const Arr qa(q, "q"), va(v, "v");
    check_size(qa.size, model_.nq, "q");
    check_size(va.size, model_.nv, "v");
    check_finite(qa.vec(), "q");
    check_finite(va.vec(), "v");
    q_ = qa.vec();
    v_ = va.vec();
    compute();
  }

  // Read-only views of the current state's A, A⁻¹, b + g, g (updated in place, like
  // pinocchio's data.M).
  nb::object M() { return np_view(data_.M.data(), model_.nv, model_.nv, nb::find(this)); }
  nb::object Minv() { return np_view(data_.Minv.data(), model_.nv, model_.nv, nb::find(this)); }
  nb::object nle() { return np_view(data_.nle.data(), model_.nv, -1, nb::find(this)); }
  nb::object g() { return np_view(data_.g.data(), model_.nv, -1, nb::find(this)); }
  nb::object q() { return np_view(q_.data(), model_.nq, -1, nb::find(this)); }
  nb::object v() { return np_view(v_.data(), model_.nv, -1, nb::find(this)); }

  // Frames: Jacobian (6 × nv, [linear; angular], LOCAL_WORLD_ALIGNED), pose, J̇ q̇ ----------------
  nb::object frame_jacobian(int fid)
  {
    jacobian6(fid);
    return np_matrix(J6_);
  }
  nb::tuple frame_pose(int fid) const
  {
    const pin::SE3 oMf = pose(fid);
    return nb::make_tuple(np_vector(oMf.translation()), np_matrix(oMf.rotation()));
  }
  nb::object frame_Jdot_v(int fid) const { return np_vector(jdot_v(fid)); }

  // dynamics.operational_space: (J, Λ, Λ⁻¹, J̄, N, μ, p, rank, dropped) of the rows `rows`
  // (indices into [linear; angular]) of frame fid's 6-D task.
  nb::tuple operational_space(int fid, const std::vector<int> & rows, double rcond)
  {
    jacobian6(fid);
    const Vec6 jdv6 = jdot_v(fid);
    const Index m = (Index)rows.size();
    os_J_.resize(m, model_.nv);
    os_jdv_.resize(m);
    for (Index i = 0; i < m; ++i)
    {
      const int r = rows[(size_t)i];
      if (r < 0 || r > 5)
        throw std::out_of_range("task row " + std::to_string(r) + " not in 0..5");
      os_J_.row(i) = J6_.row(r);
      os_jdv_[i] = jdv6[r];
    }
    return task_space_impl(rcond);
  }

  // dynamics.task_space for any task Jacobian J (m × nv) and J̇ q̇ (m,).
  nb::tuple task_space(nb::handle J, nb::handle Jdot_v, double rcond)
  {
    const Arr Ja(J, "J", 2, 2), ja(Jdot_v, "Jdot_v");
    if (Ja.cols != model_.nv || ja.size != Ja.rows)
      throw std::invalid_argument("J must be (m, nv) and Jdot_v (m,)");
    os_J_ = Ja.mat();
    os_jdv_ = ja.vec();
    return task_space_impl(rcond);
  }

  // WholeBodyController.compute on a Plan, at the kernel's state: every level's (J, J̇ q̇, F*)
  // (evaluated here, or by the task's own compute()), then the recursion of control.py:
  // - an operational-space level: J_{k|p} = J_k N_{k−1}, Λ_{k|p} robust,
  //   F_k = Λ_{k|p} (F*_k − J_k a_{k−1} − J̇_k q̇) (then hook(F, Λ, sensors) if any),
  //   Γ += J_{k|p}ᵀ F_k, a_k = a_{k−1} + A⁻¹ J_{k|p}ᵀ F_k, N_k = N_{k−1} − J̄_{k|p} J_{k|p};
  // - a joint-space level (J = I: a posture): Γ += N_{k−1}ᵀ A N_{k−1} (F*_k − a_{k−1} − J̇_k q̇),
  //   a_k = a_{k−1} + N_{k−1} (F*_k − a_{k−1} − J̇_k q̇), N_k = 0;
  // - projected (posture_mode="projected", the last level a PostureTask):
  //   Γ += N_{K−1}ᵀ (Γ_posture + b + g);
  // and finally Γ += N_Kᵀ (b + g). Returns None when the plan is stale, else
  // (τ clipped to ±tau_limit, Γ unclipped, ranks, dims, saturated).
  nb::object cycle(Plan & plan, nb::handle sensors, double rcond, nb::handle tau_limit,
                   bool projected)
  {
    if (!plan.current())
      return nb::none();
    const Index nv = model_.nv;
    const Arr lim(tau_limit, "tau_limit");
    check_size(lim.size, nv, "tau_limit");
    const size_t K = plan.levels.size();
    if (work_.size() < K)
      work_.resize(K);
    const bool project_last = projected && plan.last_posture && K > 1;
    nb::tuple ranks = nb::steal<nb::tuple>(PyTuple_New((Py_ssize_t)K));
    nb::tuple dims = nb::steal<nb::tuple>(PyTuple_New((Py_ssize_t)K));
    auto put = [](nb::tuple & t, size_t i, Index x) {
      PyTuple_SET_ITEM(t.ptr(), (Py_ssize_t)i, PyLong_FromSsize_t((Py_ssize_t)x));
    };
    // N_{k−1} = I − Σ_{i<k} J̄_{i|p} J_{i|p} over the operational-space levels i above (`ops_`),
    // applied as products with their J̄ᵀ (JbarT) and J_{i|p} (Jp), never formed; `zero`: N = 0
    // (after a joint-space level).
    ops_.clear();
    bool zero = false;
    Gamma_.setZero();
    acc_.noalias() = -(data_.Minv * data_.nle); // a_{k−1} = A⁻¹ (Γ_{<k} − b − g)
    Index free = nv;                            // rank of N_{k−1}
    if (K == 0)
      Gamma_ = data_.nle; // N_0ᵀ (b + g)
    for (size_t k = 0; k < K; ++k)
    {
      Level & L = plan.levels[k];
      LevelWork & w = work_[k];
      evaluate_level(plan, L, w);
      if (project_last && k == K - 1)
      {
        tmp_ = w.torque + data_.nle;
        null_transpose(tmp_, zero);
        Gamma_ += tmp_;
        put(ranks, k, nv);
        put(dims, k, nv);
        break;
      }
      const Index m = w.m;
      put(dims, k, m);
      w.rhs = w.Fs - w.jdv;
      if (w.identity)
      { // a joint-space level: N_{k−1}ᵀ A N_{k−1} x = N_{k−1}ᵀ Λ_{k|p} N_{k−1} x exactly
        w.rhs -= acc_;
        w.F = w.rhs;
        null_apply(w.F, zero); // N_{k−1} x: the acceleration this level realises
        w.tau.noalias() = data_.M * w.F;
        null_transpose(w.tau, zero);
        Gamma_ += w.tau;
        acc_ += w.F;
        zero = true;
        put(ranks, k, free);
        free = 0;
        continue;
      }
      const auto & J = w.J;
      const Vec * scale = nullptr;
      w.Jp = J;
      if (k > 0)
      { // J_{k|p} = J_k N_{k−1}; singularity test in the task's own (unprojected) units
        if (zero)
          w.Jp.setZero();
        else
          for (size_t i : ops_)
          {
            product(JJ_, J, work_[i].JbarT.transpose());
            product(w.Jp, JJ_, work_[i].Jp, -1.0);
          }
        product(w.JMinv, J, data_.Minv);
        w.scale = J.cwiseProduct(w.JMinv).rowwise().sum();
        scale = &w.scale;
      }
      product(w.JpMinv, w.Jp, data_.Minv);
      product(w.Li, w.JpMinv, w.Jp.transpose());
      symmetrize(w.Li);
      w.inv.compute(w.Li, rcond, scale, false);
      const Mat & Lambda = w.inv.Lambda;
      w.rhs.noalias() -= J * acc_; // F_k = Λ_{k|p} (F*_k − J_k a_{k−1} − J̇_k q̇)
      w.F.noalias() = Lambda * w.rhs;
      if (!L.hook.is_none())
      {
        const Arr f2(L.hook(np_vector(w.F), np_matrix(Lambda), sensors), "force hook result");
        check_size(f2.size, m, "force hook result");
        w.F = f2.vec();
      }
      w.tau.noalias() = w.Jp.transpose() * w.F; // Γ += J_{k|p}ᵀ F_k
      Gamma_ += w.tau;
      put(ranks, k, w.inv.rank);
      free -= w.inv.rank;
      if (k + 1 == K)
      { // the last level: N_Kᵀ (b + g) = N_{K−1}ᵀ (b + g) − J_{K|p}ᵀ J̄_{K|p}ᵀ (b + g)
        tmp_ = data_.nle;
        null_transpose(tmp_, zero);
        Gamma_ += tmp_;
        tmp_.noalias() = w.JpMinv * data_.nle;
        w.rhs.noalias() = Lambda * tmp_;
        Gamma_.noalias() -= w.Jp.transpose() * w.rhs;
        break;
      }
      acc_.noalias() += w.JpMinv.transpose() * w.F; // a_k = a_{k−1} + A⁻¹ J_{k|p}ᵀ F_k
      product(w.JbarT, Lambda, w.JpMinv);           // N_k = N_{k−1} − J̄_{k|p} J_{k|p}
      ops_.push_back(k);
    }
    // Γ is finite for finite inputs; never pass a non-finite one on (control.py)
    const Vec & safe = Gamma_.allFinite() ? Gamma_ : data_.nle;
    tmp_ = safe.cwiseMax(-lim.vec()).cwiseMin(lim.vec());
    const bool saturated = (tmp_.array() != safe.array()).any();
    return nb::make_tuple(np_vector(tmp_), np_vector(Gamma_), ranks, dims, saturated);
  }

  // SelfCollisionAvoidance.distances: the surface distance ‖c_1 − c_2‖ − r_1 − r_2 (m) of every
  // capsule pair, from the behaviour's description (as in a Plan: opspace._fast).
  nb::object capsule_distances(nb::handle desc)
  {
    const Behaviour b = make_behaviour(desc);
    if (b.kind != Behaviour::SelfCollision)
      throw std::invalid_argument("capsule_distances needs a self-collision description");
    capsule_points(b);
    const size_t P = b.pi.size();
    double * out;
    nb::object d = np_empty((Index)P, -1, out);
    Eigen::Vector3d c1, c2;
    for (size_t p = 0; p < P; ++p)
    {
      const int i = b.pi[p], j = b.pj[p];
      segment_closest(sc_A_[i], sc_B_[i], sc_A_[j], sc_B_[j], c1, c2);
      const Eigen::Vector3d e = c1 - c2;
      out[p] = std::sqrt(e.dot(e)) - b.radius_sum[(Index)p];
    }
    return d;
  }

  // (J, J̇ q̇, F*) of level i of the plan at the kernel's state, as task.compute(data) returns
  // them, with the same attributes left on the tasks (error, torque, angle).
  nb::tuple evaluate(Plan & plan, size_t i)
  {
    if (i >= plan.levels.size())
      throw std::out_of_range("level index out of range");
    LevelWork & w = eval_work_;
    evaluate_level(plan, plan.levels[i], w);
    if (w.identity && plan.levels[i].posture)
      return nb::make_tuple(np_matrix(I_), np_vector(Vec::Zero(model_.nv)), np_vector(w.Fs));
    return nb::make_tuple(np_matrix(w.J), np_vector(w.jdv), np_vector(w.Fs));
  }

private:
  // dst (+)= s · a b: a coefficient-based product when a has few rows (a task level of 2 or 3
  // rows: Eigen's blocked GEMM costs more in packing than in arithmetic there).
  template<class D, class A, class B>
  static void product(D & dst, const A & a, const B & b, double s = 0.0)
  {
    if (s == 0.0)
    {
      if (a.rows() <= 6)
        dst.noalias() = a.lazyProduct(b);
      else
        dst.noalias() = a * b;
    }
    else if (a.rows() <= 6)
      dst.noalias() += s * a.lazyProduct(b);
    else
      dst.noalias() += s * (a * b);
  }

  // x ← N_{k−1} x = x − Σ_i J̄_{i|p} (J_{i|p} x) (see cycle)
  void null_apply(Vec & x, bool zero)
  {
    if (zero)
    {
      x.setZero();
      return;
    }
    nul_ = x;
    for (size_t i : ops_)
    {
      small_.noalias() = work_[i].Jp * nul_;
      x.noalias() -= work_[i].JbarT.transpose() * small_;
    }
  }
  // y ← N_{k−1}ᵀ y = y − Σ_i J_{i|p}ᵀ (J̄_{i|p}ᵀ y)
  void null_transpose(Vec & y, bool zero)
  {
    if (zero)
    {
      y.setZero();
      return;
    }
    nul_ = y;
    for (size_t i : ops_)
    {
      small_.noalias() = work_[i].JbarT * nul_;
      y.noalias() -= work_[i].Jp.transpose() * small_;
    }
  }

  // ---------------------------------------------------------------- evaluating a plan's level
  void evaluate_level(const Plan & plan, Level & L, LevelWork & w)
  {
    const Index nv = model_.nv;
    if (L.posture)
    {
      posture(plan, L, w);
      w.identity = true;
      w.m = nv;
      return;
    }
    Index m = 0;
    for (Part & p : L.parts)
    {
      if (p.kind == Part::Frame)
        frame_part(p);
      else if (p.kind == Part::Pointing)
        pointing_part(plan, p);
      else
        python_part(p, nv);
      m += p.J.rows();
    }
    w.m = m;
    if (L.parts.size() == 1)
    {
      const Part & p = L.parts[0];
      w.J = p.J;
      w.jdv = p.jdv;
      w.Fs = p.F;
      // J = I (a task running its own compute() that is a posture): a joint-space level
      w.identity = p.kind == Part::Python && m == nv && (p.J.array() == I_.array()).all();
    }
    else
    {
      w.J.resize(m, nv);
      w.jdv.resize(m);
      w.Fs.resize(m);
      Index r = 0;
      for (const Part & p : L.parts)
      {
        const Index mp = p.J.rows();
        w.J.middleRows(r, mp) = p.J;
        w.jdv.segment(r, mp) = p.jdv;
        w.Fs.segment(r, mp) = p.F;
        r += mp;
      }
      w.identity = false;
    }
    if (L.stack)
    { // TaskStack.error: the tasks' errors, stacked
      Index n = 0;
      for (const Part & p : L.parts)
        n += p.e.size();
      double * pe;
      nb::object e = np_empty(n, -1, pe);
      for (const Part & p : L.parts)
      {
        std::copy(p.e.data(), p.e.data() + p.e.size(), pe);
        pe += p.e.size();
      }
      set(L.task, S_error, e);
    }
  }

  // Frame task (tasks/frame.py): F* = ẍ_d − k_p e − k_v (ẋ − ẋ_d), e = [x − x_d; log3(R R_dᵀ)],
  // at frame fid (J6_ is left holding its Jacobian). which: 0 position (rows 0–2 of e, F are
  // set), 1 orientation (rows 3–5), 2 pose (all six). Returns J̇ q̇ (6).
  Vec6 frame_law(int fid, int which, const Eigen::Vector3d & x_d, const Eigen::Vector3d & xd_d,
                 const Eigen::Vector3d & xdd_d, double kp, double kv, const Eigen::Matrix3d & R_d,
                 const Eigen::Vector3d & w_d, const Eigen::Vector3d & wd_d, double kp_rot,
                 double kv_rot, Vec6 & e, Vec6 & F)
  {
    jacobian6(fid);
    const pin::SE3 oMf = pose(fid);
    const Vec6 twist = J6_ * v_;
    if (which != 1)
    {
      e.head<3>() = oMf.translation() - x_d;
      F.head<3>() = xdd_d - kp * e.head<3>() - kv * (twist.head<3>() - xd_d);
    }
    if (which != 0)
    {
      e.tail<3>() = pin::log3(Eigen::Matrix3d(oMf.rotation() * R_d.transpose()));
      F.tail<3>() = wd_d - kp_rot * e.tail<3>() - kv_rot * (twist.tail<3>() - w_d);
    }
    return jdot_v(fid);
  }

 public:
  // frame_law for a task of Python's (the force task's motion part, tasks/force.py): returns
  // (J, J̇ q̇, F*, e) of the rows `which` selects; the unused targets of 0 and 1 are ignored.
  nb::tuple frame_task(int fid, int which, nb::handle x_d, nb::handle xd_d, nb::handle xdd_d,
                       double kp, double kv, nb::handle R_d, nb::handle w_d, nb::handle wd_d,
                       double kp_rot, double kv_rot)
  {
    if (which < 0 || which > 2)
      throw std::invalid_argument("which must be 0 (position), 1 (orientation) or 2 (pose)");
    Eigen::Vector3d x = Eigen::Vector3d::Zero(), xd = x, xdd = x, w = x, wd = x;
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    auto vec3 = [](nb::handle h, const char * name) {
      const Arr a(h, name);
      check_size(a.size, 3, name);
      return Eigen::Vector3d(a.vec());
    };
    if (which != 1)
      x = vec3(x_d, "x_d"), xd = vec3(xd_d, "xd_d"), xdd = vec3(xdd_d, "xdd_d");
    if (which != 0)
    {
      const Arr Ra(R_d, "R_d", 2, 2);
      if (Ra.rows != 3 || Ra.cols != 3)
        throw std::invalid_argument("R_d must be 3 × 3");
      R = Ra.mat();
      w = vec3(w_d, "w_d"), wd = vec3(wd_d, "wd_d");
    }
    Vec6 e, F;
    const Vec6 jdv6 = frame_law(fid, which, x, xd, xdd, kp, kv, R, w, wd, kp_rot, kv_rot,
                                e, F);
    const Index r0 = which == 1 ? 3 : 0, m = which == 2 ? 6 : 3;
    return nb::make_tuple(np_matrix(J6_.middleRows(r0, m)), np_vector(jdv6.segment(r0, m)),
                          np_vector(F.segment(r0, m)), np_vector(e.segment(r0, m)));
  }

 private:
  void frame_part(Part & p)
  {
    Eigen::Vector3d x = Eigen::Vector3d::Zero(), xd = x, xdd = x, wv = x, wd = x;
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    double kp = 0, kv = 0, kp_rot = 0, kv_rot = 0;
    if (p.which != 1)
    {
      x = get_vec3(p.pos, S_x_d, "x_d"), xd = get_vec3(p.pos, S_xd_d, "xd_d");
      xdd = get_vec3(p.pos, S_xdd_d, "xdd_d");
      kp = get_double(p.pos, S_kp), kv = get_double(p.pos, S_kv);
    }
    if (p.which != 0)
    {
      const Arr Ra(get(p.ori, S_R_d), "R_d", 2, 2);
      if (Ra.rows != 3 || Ra.cols != 3)
        throw std::invalid_argument("R_d must be 3 × 3");
      R = Ra.mat();
      wv = get_vec3(p.ori, S_w_d, "w_d"), wd = get_vec3(p.ori, S_wd_d, "wd_d");
      kp_rot = get_double(p.ori, S_kp), kv_rot = get_double(p.ori, S_kv);
    }
    Vec6 e, F;
    const Vec6 jdv6 = frame_law(p.fid, p.which, x, xd, xdd, kp, kv, R, wv, wd, kp_rot, kv_rot, e, F);
    const Index r0 = p.which == 1 ? 3 : 0, m = p.which == 2 ? 6 : 3;
    p.J = J6_.middleRows(r0, m);
    p.jdv = jdv6.segment(r0, m);
    p.F = F.segment(r0, m);
    p.e = e.segment(r0, m);
    if (p.which == 0)
      set(p.pos, S_error, np_vector(p.e));
    else if (p.which == 1)
      set(p.ori, S_error, np_vector(p.e));
    else
    {
      set(p.pos, S_error, np_vector(e.head<3>()));
      set(p.ori, S_error, np_vector(e.tail<3>()));
      set(p.task, S_error, np_vector(p.e));
    }
  }

  // Pointing task (tasks/pointing.py): J = Yᵀ J_ω, J̇ q̇ = Yᵀ (J̇ q̇)_ω, e = −Yᵀ φ,
  // F* = −k_p e − k_v Yᵀ (ω − ω_d), ω_d = d̂ × (ṗ_t − ṗ) / ρ for a target point.
  void pointing_part(const Plan & plan, Part & p)
  {
    constexpr double tiny = 1e-12;
    jacobian6(p.fid);
    const pin::SE3 oMf = pose(p.fid);
    const Eigen::Matrix3d & R = oMf.rotation();
    const Eigen::Vector3d u = R.col(p.axis);
    Eigen::Matrix<double, 3, 2> Y;
    Y.col(0) = R.col(p.p0);
    Y.col(1) = R.col(p.p1);
    const Vec6 twist = J6_ * v_;
    Eigen::Vector3d w = twist.tail<3>(), d;
    nb::object point = get(p.task, S_point);
    if (point.is_none())
      d = get_vec3(p.task, S_direction, "direction");
    else
    {
      const Arr pt(point, "point");
      check_size(pt.size, 3, "point");
      const Eigen::Vector3d r = Eigen::Vector3d(pt.p) - oMf.translation();
      const double rho = std::sqrt(r.dot(r));
      if (rho < 1e-6)
        plan.fail(p.task, "target point is at the frame origin");
      d = r / rho;
      const Eigen::Vector3d vel = get_vec3(p.task, S_velocity, "velocity");
      w -= d.cross(vel - twist.head<3>()) / rho; // relative to the line of sight
    }
    const Eigen::Vector3d cr = u.cross(d);
    const double s = std::sqrt(cr.dot(cr)), c = u.dot(d), angle = std::atan2(s, c);
    Eigen::Vector3d phi;
    if (s > tiny)
      phi = cr * (angle / s);
    else if (c > 0)
      phi.setZero();
    else // opposite: turn about the first perpendicular axis
      phi = Y.col(0) * M_PI;
    const double kp = get_double(p.task, S_kp), kv = get_double(p.task, S_kv);
    p.e = -(Y.transpose() * phi);
    p.F = -kp * p.e - kv * (Y.transpose() * w);
    p.J.noalias() = Y.transpose() * J6_.bottomRows<3>();
    p.jdv = Y.transpose() * jdot_v(p.fid).tail<3>();
    set(p.task, S_error, np_vector(p.e));
    set(p.task, S_angle, nb::steal(PyFloat_FromDouble(angle)));
  }

  // A task the kernel does not know: its own compute() -> (J, J̇ q̇, F*); its error for a stack.
  void python_part(Part & p, Index nv)
  {
    nb::object res = p.compute();
    nb::sequence t = nb::borrow<nb::sequence>(res);
    if (nb::len(t) != 3)
      throw std::invalid_argument("compute() must return (J, Jdot_v, F_star)");
    const Arr Ja(t[0], "J", 2, 2), ja(t[1], "Jdot_v"), fa(t[2], "F_star");
    const Index m = Ja.rows;
    if (Ja.cols != nv || ja.size != m || fa.size != m)
      throw std::invalid_argument("compute(): J must be (m, nv), Jdot_v and F_star (m,)");
    p.J = Ja.mat();
    p.jdv = ja.vec();
    p.F = fa.vec();
    PyObject * err = PyObject_GetAttr(p.task.ptr(), S_error);
    if (!err)
    {
      PyErr_Clear();
      p.e.resize(0);
      return;
    }
    nb::object eo = nb::steal(err);
    const Arr ea(eo, "error", 0, 1);
    p.e = ea.vec();
  }

  // Posture task (tasks/posture.py): ∇V = Σ_b ∇V_b (in the behaviours' order),
  // Γ_posture = −∇V − k_v ⊙ diag(A) ⊙ q̇, F* = A⁻¹ Γ_posture (J = I, J̇ q̇ = 0).
  void posture(const Plan & plan, const Level & L, LevelWork & w)
  {
    const Index nv = model_.nv;
    grad_.setZero(nv);
    for (const Behaviour & b : L.behaviours)
    {
      switch (b.kind)
      {
      case Behaviour::Nominal:
        nominal_gradient(b.obj);
        break;
      case Behaviour::Limits:
        limits_gradient(b);
        break;
      case Behaviour::Coordination:
      {
        const Arr u(get(b.obj, S_u), "u"), r_nom(get(b.obj, S_r_nominal), "r_nominal"),
          h_nom(get(b.obj, S_h_nominal), "h_nominal");
        check_size(u.size, 3, "u");
        check_size(r_nom.size, 2, "r_nominal");
        check_size(h_nom.size, 2, "h_nominal");
        base_arm_gradient(b.f0, b.f1, u.vec(), r_nom.vec(), h_nom.vec(),
                          get_double(b.obj, S_K_base), get_double(b.obj, S_K_heading));
        nominal_gradient(b.arm);
        break;
      }
      case Behaviour::SelfCollision:
        self_collision_gradient(b);
        break;
      case Behaviour::Upright:
      { // ∇V = −K J_ωᵀ (u × e_up)
        const Eigen::Vector3d up = get_vec3(b.obj, S_up, "up");
        const Eigen::Vector3d u = pose(b.f0).rotation().col(b.axis);
        jacobian6(b.f0);
        grad_.noalias() -= get_double(b.obj, S_K) * (J6_.bottomRows<3>().transpose() * u.cross(up));
        break;
      }
      case Behaviour::Gaze:
      { // ∇V = −K [J_ωᵀ (u × d̂) − J_vᵀ (I − d̂ d̂ᵀ) u / ρ]
        const Eigen::Vector3d target = get_vec3(b.obj, S_target, "target");
        const pin::SE3 oMf = pose(b.f0);
        const Eigen::Vector3d r = target - oMf.translation(), u = oMf.rotation().col(b.axis);
        const double rho = r.norm();
        if (rho < 1e-6)
          plan.fail(b.obj, "target is at the eye point");
        const Eigen::Vector3d d = r / rho, w_lin = (u - d * d.dot(u)) / rho;
        jacobian6(b.f0);
        const double K = get_double(b.obj, S_K);
        grad_.noalias() -= K * (J6_.bottomRows<3>().transpose() * u.cross(d));
        grad_.noalias() += K * (J6_.topRows<3>().transpose() * w_lin);
        break;
      }
      case Behaviour::Python:
      {
        const Arr g(b.gradient(), "gradient");
        check_size(g.size, nv, "gradient");
        grad_ += g.vec();
        break;
      }
      }
    }
    const Arr kva(get(L.task, S_kv), "kv", 0, 1);
    if (kva.size != 1)
      check_size(kva.size, nv, "kv");
    w.torque.resize(nv);
    for (Index i = 0; i < nv; ++i)
      w.torque[i] = -grad_[i] - kva.p[kva.size == 1 ? 0 : i] * data_.M(i, i) * v_[i];
    w.Fs.noalias() = data_.Minv * w.torque;
    w.jdv.setZero(nv);
    set(L.task, S_error, np_vector(grad_));
    set(L.task, S_torque, np_vector(w.torque));
  }

  // NominalPosture: ∇V = s ⊙ (q ⊖ q_nom)
  void nominal_gradient(nb::handle obj)
  {
    const Arr qn(get(obj, S_q_nominal), "q_nominal"), s(get(obj, S_stiffness), "stiffness");
    check_size(qn.size, model_.nq, "q_nominal");
    check_size(s.size, model_.nv, "stiffness");
    pin::difference(model_, qn.vec(), q_, tmp_);
    grad_.array() += s.vec().array() * tmp_.array();
  }

  // JointLimitAvoidance: ∇V_iv = s ⊙ [max(0, q_iq − upper_on) − max(0, lower_on − q_iq)]
  void limits_gradient(const Behaviour & b)
  {
    const Arr up(get(b.obj, S_upper_on), "upper_on"), lo(get(b.obj, S_lower_on), "lower_on"),
      s(get(b.obj, S_stiffness), "stiffness", 0, 1);
    const Index n = (Index)b.iq.size();
    if (up.size != n || lo.size != n || (s.size != n && s.size != 1))
      throw std::invalid_argument("joint-limit arrays must have equal lengths");
    for (Index i = 0; i < n; ++i)
    {
      const int64_t iq = b.iq[(size_t)i], iv = b.iv[(size_t)i];
      if (iq < 0 || iq >= model_.nq || iv < 0 || iv >= model_.nv)
        throw std::out_of_range("joint-limit index out of range");
      const double qi = q_[iq];
      const double over = std::max(0.0, qi - up.p[i]), under = std::max(0.0, lo.p[i] - qi);
      grad_[iv] += s.p[s.size == 1 ? 0 : i] * (over - under);
    }
  }

  // The capsules' end points A, B and their bodies' origins o in the world (m).
  void capsule_points(const Behaviour & b)
  {
    const size_t G = b.frames.size();
    sc_A_.resize(G);
    sc_B_.resize(G);
    sc_o_.resize(G);
    for (size_t g = 0; g < G; ++g)
    {
      const pin::SE3 oMf = pose(b.frames[g]);
      sc_o_[g] = oMf.translation();
      sc_A_[g] = oMf.rotation() * b.a_local[g] + sc_o_[g];
      sc_B_[g] = oMf.rotation() * b.b_local[g] + sc_o_[g];
    }
  }

  // SelfCollisionAvoidance (behaviors/humanoid.py): for each pair within reach of d0 (bounding
  // spheres), d = ‖c_1 − c_2‖ − r_1 − r_2 from the capsules' closest axis points; with d < d0,
  // n = (c_1 − c_2)/‖c_1 − c_2‖ and w = K_p (d0 − d) (N): the wrenches ±[w n; w (c − o) × n]
  // on the two bodies, and ∇V −= Σ_bodies J_bodyᵀ W_body.
  void self_collision_gradient(const Behaviour & b)
  {
    const double d0 = get_double(b.obj, S_d0);
    const Arr K(get(b.obj, S_stiffness), "stiffness");
    const size_t G = b.frames.size(), P = b.pi.size();
    check_size(K.size, (Index)P, "stiffness");
    capsule_points(b);
    sc_W_.assign(G, Vec6::Zero());
    sc_used_.assign(G, 0);
    Eigen::Vector3d c1, c2;
    for (size_t p = 0; p < P; ++p)
    {
      const int i = b.pi[p], j = b.pj[p];
      const Eigen::Vector3d delta = (sc_A_[i] + sc_B_[i]) - (sc_A_[j] + sc_B_[j]);
      const double reach = 2.0 * (b.bound_sum[(Index)p] + d0);
      if (!(delta.dot(delta) < reach * reach))
        continue;
      segment_closest(sc_A_[i], sc_B_[i], sc_A_[j], sc_B_[j], c1, c2);
      const Eigen::Vector3d e = c1 - c2;
      const double dist = std::sqrt(e.dot(e)), d = dist - b.radius_sum[(Index)p];
      if (!(d < d0))
        continue;
      const Eigen::Vector3d n = dist > 1e-12 ? Eigen::Vector3d(e / std::max(dist, 1e-12))
                                             : Eigen::Vector3d(0.0, 0.0, 1.0);
      const double wk = K.p[p] * (d0 - d);
      sc_W_[i].head<3>() += wk * n;
      sc_W_[i].tail<3>() += wk * (c1 - sc_o_[i]).cross(n);
      sc_W_[j].head<3>() -= wk * n;
      sc_W_[j].tail<3>() -= wk * (c2 - sc_o_[j]).cross(n);
      sc_used_[i] = sc_used_[j] = 1;
    }
    for (size_t g = 0; g < G; ++g)
      if (sc_used_[g])
      {
        jacobian6(b.frames[g]);
        grad_.noalias() -= J6_.transpose() * sc_W_[g];
      }
  }
  static bool is_float64(nb::handle h)
  {
    return PyArray_Check(h.ptr())
           && PyArray_TYPE(reinterpret_cast<PyArrayObject *>(h.ptr())) == NPY_DOUBLE;
  }

  // Everything that depends on (q_, v_).
  void compute()
  {
    // One pass: A (upper triangle), b + g, world joint Jacobians (data.J), placements (oMi),
    // composite inertias (oYcrb) and data.a = the spatial accelerations at q̈ = 0 without
    // gravity, so J̇ q̇ needs no second kinematics pass.
    pin::computeAllTerms(model_, data_, q_, v_);
    data_.M.triangularView<Eigen::StrictlyLower>() = data_.M.transpose();
    // g = Σ_i S_iᵀ (oYcrb_i (−gravity)): computeGeneralizedGravity without its extra pass.
    const pin::Motion minus_gravity = -model_.gravity;
    for (pin::JointIndex i = 1; i < (pin::JointIndex)model_.njoints; ++i)
    {
      const auto & joint = model_.joints[i];
      const pin::Force f = data_.oYcrb[i] * minus_gravity;
      data_.g.segment(joint.idx_v(), joint.nv()).noalias() =
        data_.J.middleCols(joint.idx_v(), joint.nv()).transpose() * f.toVector();
    }
    b_ = data_.nle - data_.g;
    // A⁻¹ from the tree-sparse factorisation A = U D Uᵀ (reads the upper triangle of A only).
    pin::cholesky::decompose(model_, data_);
    pin::cholesky::computeMinv(model_, data_, data_.Minv);
    data_.Minv.triangularView<Eigen::StrictlyLower>() = data_.Minv.transpose();
  }

  // grad_ += the geometric terms of BaseArmCoordination (behaviors/posture.py): with
  // r = [R_bᵀ (p_e − p_b)]_xy, h = [R_bᵀ R_e u]_xy, K_b (∂r/∂q)ᵀ (r − r_nom) + K_h (∂h/∂q)ᵀ (h − h_nom),
  // ∂r/∂q = [R_bᵀ (J_e,lin − J_b,lin + [p_e − p_b]× J_b,ang)]_xy, ∂h/∂q = [−R_bᵀ [R_e u]× (J_e,ang − J_b,ang)]_xy.
  void base_arm_gradient(int fb, int fe, const Eigen::Vector3d & u, const Eigen::Vector2d & r_nom,
                         const Eigen::Vector2d & h_nom, double K_base, double K_heading)
  {
    jacobian6(fb);
    Jb_ = J6_;
    jacobian6(fe);
    const auto & Je = J6_;
    const pin::SE3 oMb = pose(fb), oMe = pose(fe);
    const Eigen::Matrix3d RbT = oMb.rotation().transpose();
    const Eigen::Vector3d d = oMe.translation() - oMb.translation(), w = oMe.rotation() * u;
    D3_.noalias() = RbT * (Je.topRows<3>() - Jb_.topRows<3>() + pin::skew(d) * Jb_.bottomRows<3>());
    H3_.noalias() = -RbT * (pin::skew(w) * (Je.bottomRows<3>() - Jb_.bottomRows<3>()));
    const Eigen::Vector2d er = (RbT * d).head<2>() - r_nom, eh = (RbT * w).head<2>() - h_nom;
    grad_.noalias() += K_base * (D3_.topRows<2>().transpose() * er);
    grad_.noalias() += K_heading * (H3_.topRows<2>().transpose() * eh);
  }

  void check_frame(int fid) const
  {
    if (fid < 0 || fid >= (int)model_.nframes)
      throw std::out_of_range(
        "frame id " + std::to_string(fid) + " not in [0, " + std::to_string(model_.nframes)
        + ")");
  }
  void jacobian6(int fid)
  {
    check_frame(fid);
    J6_.setZero();
    pin::getFrameJacobian(model_, data_, (pin::FrameIndex)fid, pin::LOCAL_WORLD_ALIGNED, J6_);
  }
  pin::SE3 pose(int fid) const
  {
    check_frame(fid);
    const auto & f = model_.frames[(size_t)fid];
    return data_.oMi[f.parentJoint] * f.placement;
  }
  Vec6 jdot_v(int fid) const
  {
    check_frame(fid);
    return pin::getFrameClassicalAcceleration(
             model_, data_, (pin::FrameIndex)fid, pin::LOCAL_WORLD_ALIGNED)
      .toVector();
  }

  nb::tuple task_space_impl(double rcond)
  {
    const RowMat & J = os_J_;
    LevelWork & w = os_;
    w.JMinv.noalias() = J * data_.Minv;
    w.Li.noalias() = w.JMinv * J.transpose();
    symmetrize(w.Li);
    w.inv.compute(w.Li, rcond, nullptr, true);
    const Mat & Lambda = w.inv.Lambda;
    w.JbarT.noalias() = Lambda * w.JMinv; // Λ J A⁻¹ = J̄ᵀ
    double * pN;
    nb::object N = np_empty(model_.nv, model_.nv, pN);
    Eigen::Map<RowMat> Nm(pN, model_.nv, model_.nv);
    Nm = I_;
    Nm.noalias() -= w.JbarT.transpose() * J;
    w.rhs.noalias() = w.JbarT * b_; // μ = J̄ᵀ b − Λ J̇ q̇
    w.rhs.noalias() -= Lambda * os_jdv_;
    return nb::make_tuple(
      np_matrix(J), np_matrix(Lambda), np_matrix(w.Li), np_matrix(w.JbarT.transpose()), N,
      np_vector(w.rhs), np_vector(w.JbarT * data_.g), w.inv.rank, np_matrix(w.inv.dropped));
  }

  static void symmetrize(Mat & A) { A = (0.5 * (A + A.transpose())).eval(); }

  const pin::Model & model_;
  pin::Data data_;
  Vec q_, v_, b_, acc_, Gamma_, tmp_, grad_;
  Mat I_;
  std::vector<size_t> ops_;
  RowMat JJ_;
  Vec nul_, small_;
  pin::Data::Matrix6x J6_, Jb_;
  pin::Data::Matrix3x D3_, H3_;
  RowMat os_J_;
  Vec os_jdv_;
  LevelWork os_, eval_work_;
  std::vector<LevelWork> work_;
  std::vector<Eigen::Vector3d> sc_A_, sc_B_, sc_o_;
  std::vector<Vec6> sc_W_;
  std::vector<char> sc_used_;
};

// A Plan takes part in Python's garbage collection (it holds the controller that holds it).
int plan_traverse(PyObject * self, visitproc visit, void * arg)
{
  Py_VISIT(Py_TYPE(self));
  if (!nb::inst_ready(self))
    return 0;
  int r = 0;
  nb::inst_ptr<Plan>(self)->for_each_object([&](nb::object & o) {
    if (!r && o.is_valid())
      r = visit(o.ptr(), arg);
  });
  return r;
}

int plan_clear(PyObject * self)
{
  nb::inst_ptr<Plan>(self)->for_each_object([](nb::object & o) { o = nb::object(); });
  return 0;
}

PyType_Slot plan_slots[] = {{Py_tp_traverse, (void *)plan_traverse},
                            {Py_tp_clear, (void *)plan_clear},
                            {0, nullptr}};

NB_MODULE(_kernel, m)
{
  if (PyArray_ImportNumPyAPI() < 0)
    throw nb::python_error();
  m.doc() = "opspace compiled kernel: model quantities, operational space, prioritized control "
            "(see opspace._fast)";
  m.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;

  nb::class_<KernelModel>(m, "Model", "pinocchio::Model of an MJCF file, armature set")
    .def(nb::init<const std::string &, nb::handle>(), nb::arg("mjcf_path"), nb::arg("armature"))
    .def_prop_ro("nq", [](const KernelModel & km) { return km.model.nq; })
    .def_prop_ro("nv", [](const KernelModel & km) { return km.model.nv; })
    .def("frame_names", &KernelModel::frame_names);

  nb::class_<Plan>(m, "Plan", "a controller's task hierarchy, described by opspace._fast",
                   nb::type_slots(plan_slots))
    .def(nb::init<nb::sequence, nb::sequence, bool, nb::handle>(), nb::arg("levels"),
         nb::arg("watch"), nb::arg("last_is_posture"), nb::arg("config_error"));

  nb::class_<Kernel>(m, "Kernel", "per-state quantities of a Model (one per RobotData)")
    .def(nb::init<const KernelModel &>(), nb::arg("model"), nb::keep_alive<1, 2>())
    .def_prop_ro("nq", &Kernel::nq)
    .def_prop_ro("nv", &Kernel::nv)
    .def("update", &Kernel::update, nb::arg("q"), nb::arg("v"))
    .def_prop_ro("M", &Kernel::M)
    .def_prop_ro("Minv", &Kernel::Minv)
    .def_prop_ro("nle", &Kernel::nle)
    .def_prop_ro("g", &Kernel::g)
    .def_prop_ro("q", &Kernel::q)
    .def_prop_ro("v", &Kernel::v)
    .def("frame_jacobian", &Kernel::frame_jacobian, nb::arg("fid"))
    .def("frame_pose", &Kernel::frame_pose, nb::arg("fid"))
    .def("frame_Jdot_v", &Kernel::frame_Jdot_v, nb::arg("fid"))
    .def("frame_task", &Kernel::frame_task, nb::arg("fid"), nb::arg("which"), nb::arg("x_d"),
         nb::arg("xd_d"), nb::arg("xdd_d"), nb::arg("kp"), nb::arg("kv"), nb::arg("R_d"),
         nb::arg("w_d"), nb::arg("wd_d"), nb::arg("kp_rot"), nb::arg("kv_rot"))
    .def("operational_space", &Kernel::operational_space, nb::arg("fid"), nb::arg("rows"),
         nb::arg("rcond"))
    .def("task_space", &Kernel::task_space, nb::arg("J"), nb::arg("Jdot_v"), nb::arg("rcond"))
    .def("cycle", &Kernel::cycle, nb::arg("plan"), nb::arg("sensors").none(), nb::arg("rcond"),
         nb::arg("tau_limit"), nb::arg("projected"))
    .def("evaluate", &Kernel::evaluate, nb::arg("plan"), nb::arg("level"))
    .def("capsule_distances", &Kernel::capsule_distances, nb::arg("description"));
}
