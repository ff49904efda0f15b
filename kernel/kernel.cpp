// opspace._kernel — the compiled operational-space kernel (one translation unit).
//
// A C++ transcription of the readable numpy reference: RobotData.update and its accessors
// (src/opspace/model.py), inverse_inertia_robust and task_space (src/opspace/dynamics.py),
// WholeBodyController.compute (src/opspace/control.py) as one call on a Plan of the task
// hierarchy. The tasks and posture behaviours that have a compiled form hand it a typed spec of
// themselves (frame, pointing, hybrid motion/force tasks; nominal posture, joint limits, base/arm coordination,
// capsule self-collision, upright torso, gaze) holding views of their own arrays; the others run
// their Python code from the cycle. Same formulas; it only removes the cost of many small numpy
// calls. Python side: src/opspace/backend.py; the seam: docs/architecture.md.
//
// Pinocchio objects cannot cross from eigenpy/boost.python to nanobind, so the kernel builds its
// own pinocchio::Model from the same MJCF or URDF file (same parser of the same libpinocchio as
// the `pin` package) and takes the armature from Python (which reads it with MuJoCo).
//
// Arrays: inputs are float64 numpy arrays (anything else is converted by numpy); outputs are fresh
// C-ordered numpy arrays made with the NumPy C API (nanobind's generic ndarray export costs ~0.3 µs
// per array, more than most of the arithmetic here), read-only views of the kernel's buffers, or
// the arrays a task's spec views (filled in place).

#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <pinocchio/parsers/mjcf.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <pinocchio/algorithm/cholesky.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody/visitor.hpp>
#include <pinocchio/spatial/explog.hpp>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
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

// A finite state vector, as opspace._validate.finite_vector (ValueError; the backend makes it a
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
// - when S − rcond·I is positive definite (every s_i > rcond, the usual, non-singular case)
//   nothing is dropped and Λ = D S⁻¹ D by a Cholesky of S, without the eigendecomposition (~10×
//   slower at 6 × 6); the test is ‖S⁻¹‖_F < 1/(2 rcond) (enough: ‖S⁻¹‖₂ ≤ ‖S⁻¹‖_F), else a
//   Cholesky of S − rcond·I;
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
      llt.compute(S);
      if (llt.info() == Eigen::Success)
      {
        Lambda.setIdentity(m, m);
        llt.solveInPlace(Lambda); // S⁻¹
        bool all = 2.0 * rcond * Lambda.norm() < 1.0;
        if (!all)
        {
          T = S;
          T.diagonal().array() -= rcond;
          llt.compute(T);
          all = llt.info() == Eigen::Success;
        }
        if (all)
        {
          Lambda = dinv.asDiagonal() * Lambda * dinv.asDiagonal();
          rank = (int)m;
          dropped.resize(m, 0);
          return;
        }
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
// The constant part: a pinocchio::Model from the robot's MJCF or URDF file, shared by the Kernels
// of a robot.
struct KernelModel
{
  pin::Model model;

  static KernelModel from_mjcf(const std::string & path, nb::handle armature)
  {
    KernelModel km;
    pin::mjcf::buildModel(path, km.model);
    km.set_armature(armature);
    return km;
  }

  // floating_base: a free-flyer root joint, as pinocchio.buildModelFromUrdf(path, JointModelFreeFlyer())
  static KernelModel from_urdf(const std::string & path, bool floating_base, nb::handle armature)
  {
    KernelModel km;
    if (floating_base)
      pin::urdf::buildModel(path, pin::JointModelFreeFlyer(), km.model);
    else
      pin::urdf::buildModel(path, km.model);
    km.set_armature(armature);
    return km;
  }

  void set_armature(nb::handle armature)
  {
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

// ------------------------------------------------------------------------ the state update
// The terms of pinocchio::computeAllTerms that the cycle reads, computed as it computes them
// (its CATForwardStep / CATBackwardStep, same operations in the same order, so A, b + g, J,
// oMi, v, a are bit-identical), without what nothing here reads: the centroidal momentum
// matrix and its derivative (Ag's angular correction, dAg, dJ, doYcrb, hg, dhg), the centre of
// mass (com, vcom, Jcom) and the mechanical energy.
//
// Forward pass, joint i with parent λ(i): ⁱMᵢ = placement · M_joint(q), ᵒMᵢ = ᵒM_λ · ⁱMᵢ,
// vᵢ = ⁱX_λ v_λ + S q̇ᵢ, J(:, i) = ᵒMᵢ S (world axes), ᵒYᵢ = ᵒMᵢ · Iᵢ (world inertia),
// aᵢ = ⁱX_λ a_λ + c + vᵢ × S q̇ᵢ (q̈ = 0, no gravity: J̇ q̇ of any frame of body i),
// fᵢ = Iᵢ a_gf,ᵢ + vᵢ ×* Iᵢ vᵢ (a_gf with −g at the root: the body's force at q̈ = 0).
namespace {

struct StateForward : pin::fusion::JointUnaryVisitorBase<StateForward>
{
  typedef boost::fusion::vector<const pin::Model &, pin::Data &, const Vec &, const Vec &>
    ArgsType;

  template<typename JointModel>
  static void algo(const pin::JointModelBase<JointModel> & jmodel,
                   pin::JointDataBase<typename JointModel::JointDataDerived> & jdata,
                   const pin::Model & model, pin::Data & data, const Vec & q, const Vec & v)
  {
    typedef typename pin::SizeDepType<JointModel::NV>::template ColsReturn<
      pin::Data::Matrix6x>::Type ColsBlock;
    const pin::JointIndex i = jmodel.id(), parent = model.parents[i];
    jmodel.calc(jdata.derived(), q, v);
    data.liMi[i] = model.jointPlacements[i] * jdata.M();
    data.v[i] = jdata.v();
    if (parent > 0)
    {
      data.oMi[i] = data.oMi[parent] * data.liMi[i];
      data.v[i] += data.liMi[i].actInv(data.v[parent]);
    }
    else
      data.oMi[i] = data.liMi[i];
    data.oYcrb[i] = data.oMi[i].act(model.inertias[i]);
    ColsBlock J_cols = jmodel.jointCols(data.J);
    J_cols = data.oMi[i].act(jdata.S());
    data.a_gf[i] = data.a[i] = jdata.c() + (data.v[i] ^ jdata.v());
    if (parent > 0)
      data.a[i] += data.liMi[i].actInv(data.a[parent]);
    data.a_gf[i] += data.liMi[i].actInv(data.a_gf[parent]);
    const pin::Force h = model.inertias[i] * data.v[i];
    data.f[i] = model.inertias[i] * data.a_gf[i] + data.v[i].cross(h);
  }
};

// Backward pass (leaves to root): ᵒYᵢ becomes the composite inertia of the subtree of i,
// A(i, subtree) = J(:, i)ᵀ ᵒYᵢ J(:, subtree) (the upper triangle), (b + g)ᵢ = Sᵀ fᵢ, and
// ᵒY_λ += ᵒYᵢ, f_λ += ⁱX_λ* fᵢ.
struct StateBackward : pin::fusion::JointUnaryVisitorBase<StateBackward>
{
  typedef boost::fusion::vector<const pin::Model &, pin::Data &> ArgsType;

  template<typename JointModel>
  static void algo(const pin::JointModelBase<JointModel> & jmodel,
                   pin::JointDataBase<typename JointModel::JointDataDerived> & jdata,
                   const pin::Model & model, pin::Data & data)
  {
    typedef typename pin::SizeDepType<JointModel::NV>::template ColsReturn<
      pin::Data::Matrix6x>::Type ColsBlock;
    const pin::JointIndex i = jmodel.id(), parent = model.parents[i];
    ColsBlock J_cols = jmodel.jointCols(data.J);
    ColsBlock Ag_cols = jmodel.jointCols(data.Ag);
    pin::motionSet::inertiaAction(data.oYcrb[i], J_cols, Ag_cols);
    data.M.block(jmodel.idx_v(), jmodel.idx_v(), jmodel.nv(), data.nvSubtree[i]).noalias() =
      J_cols.transpose() * data.Ag.middleCols(jmodel.idx_v(), data.nvSubtree[i]);
    jmodel.jointVelocitySelector(data.nle) = jdata.S().transpose() * data.f[i];
    data.oYcrb[parent] += data.oYcrb[i];
    data.f[parent] += data.liMi[i].act(data.f[i]);
  }
};

// Both passes at (q, v), then the armature on A's diagonal.
void update_state(const pin::Model & model, pin::Data & data, const Vec & q, const Vec & v)
{
  data.v[0].setZero();
  data.a[0].setZero();
  data.a_gf[0] = -model.gravity;
  data.oYcrb[0].setZero();
  for (pin::JointIndex i = 1; i < (pin::JointIndex)model.njoints; ++i)
    StateForward::run(model.joints[i], data.joints[i],
                      StateForward::ArgsType(model, data, q, v));
  for (pin::JointIndex i = (pin::JointIndex)(model.njoints - 1); i > 0; --i)
    StateBackward::run(model.joints[i], data.joints[i], StateBackward::ArgsType(model, data));
  data.M.diagonal() += model.armature;
}

} // namespace

// ------------------------------------------------------------------------------ the state
// What a compiled task or behaviour may read: the kernel's quantities at its current (q, v).
// Kernel (below) is a State with the work buffers of the cycle.
class State
{
public:
  explicit State(const KernelModel & km)
  : model_(km.model)
  , data_(model_)
  {
    q_ = pin::neutral(model_);
    v_.setZero(model_.nv);
    J6_.setZero(6, model_.nv);
  }

  const pin::Model & model() const { return model_; }
  const Vec & q() const { return q_; }
  const Vec & v() const { return v_; }
  const pin::Data::MatrixXs & M() const { return data_.M; } // A(q), both triangles
  const pin::Data::VectorXs & nle() const { return data_.nle; } // b(q, q̇) + g(q)

  void check_frame(int fid) const
  {
    if (fid < 0 || fid >= (int)model_.nframes)
      throw std::out_of_range(
        "frame id " + std::to_string(fid) + " not in [0, " + std::to_string(model_.nframes)
        + ")");
  }
  // The frame's Jacobian (6 × nv, [linear; angular], LOCAL_WORLD_ALIGNED), in a buffer that the
  // next call overwrites.
  const pin::Data::Matrix6x & jacobian(int fid)
  {
    check_frame(fid);
    J6_.setZero();
    pin::getFrameJacobian(model_, data_, (pin::FrameIndex)fid, pin::LOCAL_WORLD_ALIGNED, J6_);
    return J6_;
  }
  pin::SE3 pose(int fid) const
  {
    check_frame(fid);
    const auto & f = model_.frames[(size_t)fid];
    return data_.oMi[f.parentJoint] * f.placement;
  }
  // J̇ q̇ of the frame: its classical acceleration at q̈ = 0 ([linear; angular], world axes)
  Vec6 jdot_v(int fid) const
  {
    check_frame(fid);
    return pin::getFrameClassicalAcceleration(
             model_, data_, (pin::FrameIndex)fid, pin::LOCAL_WORLD_ALIGNED)
      .toVector();
  }
  // Raise the controller's typed error (opspace.errors.ConfigError) "name: what".
  [[noreturn]] void fail(const std::string & name, const std::string & what) const
  {
    PyErr_SetString(config_error_.is_valid() ? config_error_.ptr() : PyExc_ValueError,
                    (name + ": " + what).c_str());
    throw nb::python_error();
  }

protected:
  const pin::Model & model_;
  pin::Data data_;
  Vec q_, v_;
  pin::Data::Matrix6x J6_;
  nb::handle config_error_;
};

// ------------------------------------------------------------------------------ the seam
// A task or behaviour with a compiled form describes itself once with a spec (its
// compiled(data) method, src/opspace/tasks and src/opspace/behaviors): constant geometry (frame
// ids, joint indices, capsules) copied, and *views* of the numpy arrays the object owns for its
// targets, gains and outputs. Every cycle the kernel evaluates the specs (reading those arrays,
// filling the output ones: error, angle, gradient, torque); it reads no Python attribute and
// writes nothing onto the objects. A task or behaviour without a compiled form is a Python
// callable in the plan (its own compute(data) / gradient(data)), called from the cycle.
//
// A new compiled task is one struct deriving from TaskSpec (its check and evaluate) with one
// nb::class_ line in NB_MODULE, and the Python task's compiled() that builds it; a behaviour
// likewise derives from BehaviourSpec. See docs/architecture.md.
namespace {

// A float64 C-contiguous array owned by a task or behaviour, viewed in place (never copied).
struct View
{
  nb::object ref;
  double * p = nullptr;
  Index size = 0;

  View() = default;
  // want < 0: any size; output: the kernel writes it (must be writeable)
  View(nb::handle h, const char * what, Index want, bool output = false)
  {
    PyObject * o = h.ptr();
    auto * a = reinterpret_cast<PyArrayObject *>(o);
    if (
      !PyArray_Check(o) || PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(a)
      || !PyArray_ISALIGNED(a) || (output && !PyArray_ISWRITEABLE(a)))
      throw nb::type_error(
        (std::string(what) + " must be a C-contiguous float64 numpy array"
         + (output ? " (writeable)" : "") + " that the object owns")
          .c_str());
    size = (Index)PyArray_SIZE(a);
    if (want >= 0 && size != want)
      throw std::invalid_argument(
        std::string(what) + " must have " + std::to_string(want) + " entries, got "
        + std::to_string(size));
    ref = nb::borrow(h);
    p = static_cast<double *>(PyArray_DATA(a));
  }
  double operator[](Index i) const { return p[i]; }
  Eigen::Map<Vec> vec() const { return {p, size}; }
  Eigen::Map<const Eigen::Vector3d> v3() const { return Eigen::Map<const Eigen::Vector3d>(p); }
  Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> m3() const
  {
    return Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(p);
  }
};

std::vector<int64_t> indices(nb::handle h, const char * what)
{
  const IdxArr a(h, what);
  return std::vector<int64_t>(a.p, a.p + a.size);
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

void check_axis(int axis)
{
  if (axis < 0 || axis > 2)
    throw std::invalid_argument("axis must be 0, 1 or 2");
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

// A task's compiled form: (J, J̇ q̇, F*) of its rows at the state, as its compute(data) returns
// them, its outputs written into its own arrays.
struct TaskSpec
{
  std::string name;
  explicit TaskSpec(std::string name_)
  : name(std::move(name_))
  {
  }
  virtual ~TaskSpec() = default;
  virtual void check(const State & s) const = 0; // frame ids, sizes: once, when a plan is made
  virtual void evaluate(State & s, RowMat & J, Vec & jdv, Vec & F) const = 0;
  // A task with its own force control (unified motion/force: its blend_force): blends() and
  // F ← blend(F, Λ, sensors) after its level's F = Λ_{k|p} (F* − J a − J̇ q̇).
  virtual bool blends() const { return false; }
  virtual void blend(State &, Vec &, const Mat &, nb::handle) const {}
};

// A posture behaviour's compiled form: grad += ∇V(q), as its gradient(data) returns it.
struct BehaviourSpec
{
  virtual ~BehaviourSpec() = default;
  virtual void check(const State & s) const = 0;
  virtual void add_gradient(State & s, Vec & grad) const = 0;
};

// The frame law of tasks/frame.py at frame fid: e = [x − x_d; log3(R R_dᵀ)],
// F* = [ẍ_d; ω̇_d] − k_p e − k_v (twist − [ẋ_d; ω_d]). which: 0 position (rows 0–2 of e, F are
// set), 1 orientation (rows 3–5), 2 pose (all six); targets of unused rows are ignored.
// Returns the 6-D Jacobian (the state's buffer) in J6 and J̇ q̇.
Vec6 frame_law(State & s, int fid, int which, const Eigen::Vector3d & x_d,
               const Eigen::Vector3d & xd_d, const Eigen::Vector3d & xdd_d, double kp, double kv,
               const Eigen::Matrix3d & R_d, const Eigen::Vector3d & w_d,
               const Eigen::Vector3d & wd_d, double kp_rot, double kv_rot, Vec6 & e, Vec6 & F,
               const pin::Data::Matrix6x *& J6)
{
  J6 = &s.jacobian(fid);
  const pin::SE3 oMf = s.pose(fid);
  const Vec6 twist = *J6 * s.v();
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
  return s.jdot_v(fid);
}

// Frame task (tasks/frame.py): position (which = 0), orientation (1) or pose (2) of a frame.
// gains_pos = [k_p, k_v] of the position rows, gains_rot of the orientation rows; error (3 or 6)
// is filled.
struct FrameTaskSpec : TaskSpec
{
  int frame = -1, which = 0;
  View x_d, xd_d, xdd_d, gains_pos, R_d, w_d, wd_d, gains_rot, error;

  FrameTaskSpec(std::string name_, int frame_, int which_, nb::handle x_d_, nb::handle xd_d_,
                nb::handle xdd_d_, nb::handle gains_pos_, nb::handle R_d_, nb::handle w_d_,
                nb::handle wd_d_, nb::handle gains_rot_, nb::handle error_)
  : TaskSpec(std::move(name_))
  , frame(frame_)
  , which(which_)
  {
    if (which < 0 || which > 2)
      throw std::invalid_argument("which must be 0 (position), 1 (orientation) or 2 (pose)");
    if (which != 1)
    {
      x_d = View(x_d_, "x_d", 3);
      xd_d = View(xd_d_, "xd_d", 3);
      xdd_d = View(xdd_d_, "xdd_d", 3);
      gains_pos = View(gains_pos_, "gains_pos", 2);
    }
    if (which != 0)
    {
      R_d = View(R_d_, "R_d", 9);
      w_d = View(w_d_, "w_d", 3);
      wd_d = View(wd_d_, "wd_d", 3);
      gains_rot = View(gains_rot_, "gains_rot", 2);
    }
    error = View(error_, "error", which == 2 ? 6 : 3, true);
  }

  void check(const State & s) const override { s.check_frame(frame); }

  void evaluate(State & s, RowMat & J, Vec & jdv, Vec & F) const override
  {
    Eigen::Vector3d x = Eigen::Vector3d::Zero(), xd = x, xdd = x, wv = x, wd = x;
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    double kp = 0, kv = 0, kp_rot = 0, kv_rot = 0;
    if (which != 1)
    {
      x = x_d.v3(), xd = xd_d.v3(), xdd = xdd_d.v3();
      kp = gains_pos[0], kv = gains_pos[1];
    }
    if (which != 0)
    {
      R = R_d.m3();
      wv = w_d.v3(), wd = wd_d.v3();
      kp_rot = gains_rot[0], kv_rot = gains_rot[1];
    }
    Vec6 e, F6;
    const pin::Data::Matrix6x * J6;
    const Vec6 jdv6 = frame_law(s, frame, which, x, xd, xdd, kp, kv, R, wv, wd, kp_rot, kv_rot,
                                e, F6, J6);
    const Index r0 = which == 1 ? 3 : 0, m = which == 2 ? 6 : 3;
    J = J6->middleRows(r0, m);
    jdv = jdv6.segment(r0, m);
    F = F6.segment(r0, m);
    error.vec() = e.segment(r0, m);
  }
};

// Pointing task (tasks/pointing.py): the axis `axis` of a frame towards a point (aim[0] > 0) or
// a direction; gains = [k_p, k_v]; error (2) and angle (1) are filled.
// J = Yᵀ J_ω, J̇ q̇ = Yᵀ (J̇ q̇)_ω, e = −Yᵀ φ, F* = −k_p e − k_v Yᵀ (ω − ω_d),
// ω_d = d̂ × (ṗ_t − ṗ) / ρ for a target point.
struct PointingSpec : TaskSpec
{
  int frame = -1, axis = 0, p0 = 1, p1 = 2;
  View point, velocity, direction, aim, gains, error, angle;

  PointingSpec(std::string name_, int frame_, int axis_, nb::handle point_, nb::handle velocity_,
               nb::handle direction_, nb::handle aim_, nb::handle gains_, nb::handle error_,
               nb::handle angle_)
  : TaskSpec(std::move(name_))
  , frame(frame_)
  , axis(axis_)
  , point(point_, "point", 3)
  , velocity(velocity_, "velocity", 3)
  , direction(direction_, "direction", 3)
  , aim(aim_, "aim", 1)
  , gains(gains_, "gains", 2)
  , error(error_, "error", 2, true)
  , angle(angle_, "angle", 1, true)
  {
    check_axis(axis);
    p0 = axis == 0 ? 1 : 0;
    p1 = axis == 2 ? 1 : 2;
  }

  void check(const State & s) const override { s.check_frame(frame); }

  void evaluate(State & s, RowMat & J, Vec & jdv, Vec & F) const override
  {
    constexpr double tiny = 1e-12;
    const pin::Data::Matrix6x & J6 = s.jacobian(frame);
    const pin::SE3 oMf = s.pose(frame);
    const Eigen::Matrix3d & R = oMf.rotation();
    const Eigen::Vector3d u = R.col(axis);
    Eigen::Matrix<double, 3, 2> Y;
    Y.col(0) = R.col(p0);
    Y.col(1) = R.col(p1);
    const Vec6 twist = J6 * s.v();
    Eigen::Vector3d w = twist.tail<3>(), d;
    if (!(aim[0] > 0.0))
      d = direction.v3();
    else
    {
      const Eigen::Vector3d r = point.v3() - oMf.translation();
      const double rho = std::sqrt(r.dot(r));
      if (rho < 1e-6)
        s.fail(name, "target point is at the frame origin");
      d = r / rho;
      w -= d.cross(velocity.v3() - twist.head<3>()) / rho; // relative to the line of sight
    }
    const Eigen::Vector3d cr = u.cross(d);
    const double sn = std::sqrt(cr.dot(cr)), c = u.dot(d), a = std::atan2(sn, c);
    Eigen::Vector3d phi;
    if (sn > tiny)
      phi = cr * (a / sn);
    else if (c > 0)
      phi.setZero();
    else // opposite: turn about the first perpendicular axis
      phi = Y.col(0) * M_PI;
    const Eigen::Vector2d e = -(Y.transpose() * phi);
    F = -gains[0] * e - gains[1] * (Y.transpose() * w);
    J.noalias() = Y.transpose() * J6.bottomRows<3>();
    jdv = Y.transpose() * s.jdot_v(frame).tail<3>();
    error.vec() = e;
    angle.p[0] = a;
  }
};

// ---- block: the joint-space task (strips/execution.py ConfigurationTask; the strip's base)
// Coordinates `index` (of both q and q̇, as the reference indexes them: joints with nq = nv):
// J = S (rows of the identity), J̇ q̇ = 0, F* = q̈_d − k_p (q_i − q_d) − k_v (q̇_i − q̇_d)
// (rad/s², m/s²) in the reference's order of operations; gains = [k_p, k_v]; error = q_i − q_d
// is filled.
struct ConfigurationSpec : TaskSpec
{
  std::vector<int64_t> index;
  View q_d, qd_d, qdd_d, gains, error;

  ConfigurationSpec(std::string name_, nb::handle index_, nb::handle q_d_, nb::handle qd_d_,
                    nb::handle qdd_d_, nb::handle gains_, nb::handle error_)
  : TaskSpec(std::move(name_))
  , index(indices(index_, "index"))
  , q_d(q_d_, "q_d", (Index)index.size())
  , qd_d(qd_d_, "qd_d", (Index)index.size())
  , qdd_d(qdd_d_, "qdd_d", (Index)index.size())
  , gains(gains_, "gains", 2)
  , error(error_, "error", (Index)index.size(), true)
  {
    if (index.empty())
      throw std::invalid_argument("configuration task: no coordinates");
  }

  void check(const State & s) const override
  {
    for (const int64_t i : index)
      if (i < 0 || i >= s.model().nq || i >= s.model().nv)
        throw std::out_of_range("configuration task: coordinate index out of range");
  }

  void evaluate(State & s, RowMat & J, Vec & jdv, Vec & F) const override
  {
    const Index m = (Index)index.size();
    const double kp = gains[0], kv = gains[1];
    J.setZero(m, s.model().nv);
    jdv.setZero(m);
    F.resize(m);
    for (Index r = 0; r < m; ++r)
    {
      const Index i = (Index)index[(size_t)r];
      const double e = s.q()[i] - q_d[r];
      error.p[r] = e;
      J(r, i) = 1.0;
      F[r] = (qdd_d[r] - kp * e) - kv * (s.v()[i] - qd_d[r]);
    }
  }
};
// ---- end of block: the joint-space task

// The wrist force/torque sensor of a hybrid task (tasks/force.py WristForceSensor.update): with
// the tool's weight m g (N) and centre of mass c (sensor axes, m) copied, its bias, filter state
// w, last compensated reading, tare sum and counts [initialised, tare left, tare n] viewed:
// w_c = w_raw − [R_sᵀ m g ẑ ; c × (R_sᵀ m g ẑ)] − w_bias (a tare averages w_c into the bias),
// w ← w + α (w_c − w).
struct WristSensorSpec
{
  double weight = 0.0, alpha = 1.0;
  Eigen::Vector3d com;
  View bias, w, raw, tare_sum, counts;

  WristSensorSpec(double weight_, double alpha_, nb::handle com_, nb::handle bias_, nb::handle w_,
                  nb::handle raw_, nb::handle tare_sum_, nb::handle counts_)
  : weight(weight_)
  , alpha(alpha_)
  , bias(bias_, "bias", 6, true)
  , w(w_, "w", 6, true)
  , raw(raw_, "raw", 6, true)
  , tare_sum(tare_sum_, "tare_sum", 6, true)
  , counts(counts_, "counts", 3, true)
  {
    const Arr c(com_, "tool_com");
    check_size(c.size, 3, "tool_com");
    com = c.vec();
  }

  // One reading f, t (N, N·m, sensor axes) with the sensor's rotation R_s (world ← sensor).
  void update(const double * f, const double * t, const Eigen::Matrix3d & R_s) const
  {
    const Eigen::Vector3d wt = weight * R_s.row(2).transpose(); // R_sᵀ (m g ẑ)
    Vec6 wc;
    wc.head<3>() = Eigen::Map<const Eigen::Vector3d>(f) - wt;
    wc.tail<3>() = Eigen::Map<const Eigen::Vector3d>(t) - com.cross(wt);
    Eigen::Map<Vec6> b(bias.p), W(w.p), R(raw.p), S(tare_sum.p);
    double * n = counts.p; // [initialised, tare left, tare n]
    if (n[1] > 0)
    {
      S += wc;
      n[1] -= 1;
      if (n[1] == 0)
      {
        const Vec6 b_new = S / n[2];
        W += b - b_new; // the filter state follows the new bias
        b = b_new;
      }
    }
    wc -= b;
    R = wc;
    if (n[0] != 0.0)
      W = W + alpha * (wc - W);
    else
      W = wc, n[0] = 1.0;
  }
};

// Hybrid motion/force task (tasks/force.py HybridTask, and ForceTask through its callbacks) of
// frame `frame` with the wrist sensor at `sensor_frame`. Viewed: targets [x_d, ẋ_d, ω_d, ẍ_d,
// ω̇_d] (15), R_d, gains [k_p, k_v (position), k_p, k_v (orientation), k_f, k_i, k_vf, f_max,
// i_max, γ], T6 = diag(R_t, R_t), Ω = T6 diag(σ) T6ᵀ, σ, F_d, the integral (N, N·m), a normal
// reference [mode, x_n, ẋ_n] (or None) and the outputs error, x, R, twist, the sensor pose,
// wrench (F_s, task frame) and force_command.
// evaluate: (mode ≥ 1) ẋ_d += (ẋ_n − n·ẋ_d) n, (mode 2) x_d += (x_n − n·x_d) n, ẍ_d −= (n·ẍ_d) n
// with n = R_t[:, normal_axis]; e = [x − x_d; log(R R_dᵀ)], F* = Ω ([ẍ_d; ω̇_d] − k_p e −
// k_v ([ẋ; ω] − [ẋ_d; ω_d])).
// blend (the level's F = Λ Ω F*_m + μ + p): F_s = T6ᵀ [R_s f_s; R_s τ_s − (x − p_s) × R_s f_s]
// from the sensor's filtered w = [f_s; τ_s]; (F_d, integrating, γ) from step(F_s) (a state
// machine's callback) or (F_d, true, gains[9]); along each force direction (σ_i = 0),
// e_i = F_d,i − F_s,i, I_i ← clip(I_i + k_i dt e_i, ±i_max) when integrating,
// F*_i = clip(F_d,i + k_f e_i + I_i − k_vf (T6ᵀ Λ T6)_ii (T6ᵀ [ẋ; ω])_i, ±f_max) (force_command;
// 0 along the motion directions), and F += T6 (force_command + γ σ ⊙ F_s).
// A steady contact cycle of ForceTask's state machine (tasks/force.py ForceTask.steady_cycle:
// `life` = [steady, time, t_state, f_start, push, ramp_time, f_off, v_loss, approach_dir], or
// None) runs here instead of the callback: when steady ≠ 0, f_n = d F_s,a ≥ f_off and
// v_n = d n·ẋ ≤ v_loss (d = approach_dir, a = normal_axis: no dwell count starts), time and t_state
// advance by dt and (F_d, integrating, γ) = (F_d with F_d,a = d (f_start + s (push − f_start)),
// s = min(1, t_state / ramp_time) (1 when ramp_time = 0), t_state ≥ ramp_time, gains[9]),
// written into `cycle_force`.
struct HybridSpec : TaskSpec
{
  int frame = -1, sensor_frame = -1, normal_axis = 0;
  double dt = 0.0;
  nb::object key_f, key_t, sensor_obj, sense, step;
  const WristSensorSpec * sensor = nullptr;
  View targets, R_d, gains, T6, Omega, sigma, F_d, integral, normal;
  View error, x, R, twist, p_s, R_s, wrench, force_command, life, cycle_force;

  HybridSpec(std::string name_, int frame_, int sensor_frame_, std::string key_f_,
             std::string key_t_, nb::handle targets_, nb::handle R_d_, nb::handle gains_,
             double dt_, nb::handle T6_, nb::handle Omega_, nb::handle sigma_, nb::handle F_d_,
             nb::handle integral_, nb::handle sensor_, nb::handle sense_, nb::handle step_,
             nb::handle normal_, int normal_axis_, nb::handle error_, nb::handle x_,
             nb::handle R_, nb::handle twist_, nb::handle p_s_, nb::handle R_s_,
             nb::handle wrench_, nb::handle force_command_, nb::handle life_,
             nb::handle cycle_force_)
  : TaskSpec(std::move(name_))
  , frame(frame_)
  , sensor_frame(sensor_frame_)
  , normal_axis(normal_axis_)
  , dt(dt_)
  , key_f(nb::str(key_f_.c_str()))
  , key_t(nb::str(key_t_.c_str()))
  , sensor_obj(nb::borrow(sensor_))
  , sense(nb::borrow(sense_))
  , step(nb::borrow(step_))
  , sensor(nb::cast<const WristSensorSpec *>(sensor_))
  , targets(targets_, "targets", 15)
  , R_d(R_d_, "R_d", 9)
  , gains(gains_, "gains", 10)
  , T6(T6_, "T6", 36)
  , Omega(Omega_, "Omega", 36)
  , sigma(sigma_, "sigma", 6)
  , F_d(F_d_, "F_d", 6)
  , integral(integral_, "integral", 6, true)
  , error(error_, "error", 6, true)
  , x(x_, "x", 3, true)
  , R(R_, "R", 9, true)
  , twist(twist_, "twist", 6, true)
  , p_s(p_s_, "p_s", 3, true)
  , R_s(R_s_, "R_s", 9, true)
  , wrench(wrench_, "wrench", 6, true)
  , force_command(force_command_, "force_command", 6, true)
  {
    if (!normal_.is_none())
      normal = View(normal_, "normal", 3);
    if (!life_.is_none())
    {
      if (step.is_none() || normal_.is_none())
        throw std::invalid_argument(name + ": a steady cycle needs the state machine's step and "
                                           "normal reference");
      life = View(life_, "life", 9, true);
      cycle_force = View(cycle_force_, "cycle_force", 6, true);
    }
    check_axis(normal_axis);
    if (!PyCallable_Check(sense.ptr()) || !(step.is_none() || PyCallable_Check(step.ptr())))
      throw nb::type_error("sense must be callable and step callable or None");
  }

  void check(const State & s) const override
  {
    s.check_frame(frame);
    s.check_frame(sensor_frame);
  }

  using Mat6 = Eigen::Matrix<double, 6, 6, Eigen::RowMajor>;
  Eigen::Map<const Mat6> t6() const { return Eigen::Map<const Mat6>(T6.p); }

  void evaluate(State & s, RowMat & J, Vec & jdv, Vec & F) const override
  {
    double * t = targets.p; // [x_d, ẋ_d, ω_d, ẍ_d, ω̇_d]
    if (normal.p && normal[0] != 0.0)
    {
      const Mat6 & T = t6();
      const Eigen::Vector3d n = T.block<3, 1>(0, normal_axis);
      Eigen::Map<Eigen::Vector3d> x_d(t), xd_d(t + 3), xdd_d(t + 9);
      if (normal[0] == 2.0)
      {
        x_d += (normal[1] - n.dot(x_d)) * n;
        xdd_d -= n.dot(xdd_d) * n;
      }
      xd_d += (normal[2] - n.dot(xd_d)) * n;
    }
    const Eigen::Map<const Eigen::Vector3d> x_d(t), xd_d(t + 3), w_d(t + 6), xdd_d(t + 9),
      wd_d(t + 12);
    Vec6 e, F6;
    const pin::Data::Matrix6x * J6;
    jdv = frame_law(s, frame, 2, x_d, xd_d, xdd_d, gains[0], gains[1], R_d.m3(), w_d, wd_d,
                    gains[2], gains[3], e, F6, J6);
    J = *J6;
    const pin::SE3 oMf = s.pose(frame), oMs = s.pose(sensor_frame);
    Eigen::Map<Vec6>(twist.p) = *J6 * s.v();
    Eigen::Map<Vec6>(error.p) = e;
    Eigen::Map<Eigen::Vector3d>(x.p) = oMf.translation();
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.p) = oMf.rotation();
    Eigen::Map<Eigen::Vector3d>(p_s.p) = oMs.translation();
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R_s.p) = oMs.rotation();
    F = Eigen::Map<const Mat6>(Omega.p) * F6; // Ω F*_motion
  }

  bool blends() const override { return true; }

  template<class F>
  void for_each_object(F && f)
  {
    f(sensor_obj);
    f(sense);
    f(step);
  }

  // The sensor's reading from a dict of float64 arrays of 3 finite entries, else false.
  static const double * reading(nb::handle sensors, nb::handle key)
  {
    PyObject * a = PyDict_GetItem(sensors.ptr(), key.ptr());
    if (!a || !PyArray_Check(a))
      return nullptr;
    auto * arr = reinterpret_cast<PyArrayObject *>(a);
    if (PyArray_TYPE(arr) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(arr) || PyArray_SIZE(arr) != 3
        || PyArray_NDIM(arr) != 1)
      return nullptr;
    const double * p = static_cast<const double *>(PyArray_DATA(arr));
    return std::isfinite(p[0] + p[1] + p[2]) ? p : nullptr;
  }

  void blend(State & s, Vec & F, const Mat & Lambda, nb::handle sensors) const override
  {
    const Mat6 & T = t6();
    Eigen::Map<Vec6> Fs(wrench.p);
    const double * f = nullptr, * tq = nullptr;
    if (PyDict_Check(sensors.ptr()))
      f = reading(sensors, key_f), tq = reading(sensors, key_t);
    if (f && tq)
    { // sense()
      const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> Rs(R_s.p);
      sensor->update(f, tq, Rs);
      const Eigen::Map<const Vec6> w(sensor->w.p);
      Vec6 ww;
      ww.head<3>() = Rs * w.head<3>();
      ww.tail<3>() = Rs * w.tail<3>()
                     - (Eigen::Map<const Eigen::Vector3d>(x.p)
                        - Eigen::Map<const Eigen::Vector3d>(p_s.p))
                         .cross(ww.head<3>());
      Fs = T.transpose() * ww;
    }
    else // anything else: the task's own sense() (its typed errors, any mapping)
      sense(sensors);
    const double * Fd = F_d.p;
    bool integrating = true;
    double gamma = gains[9];
    nb::object res, fd_ref; // keep step's result alive
    if (steady_contact_cycle(T, Fs))
    {
      Fd = cycle_force.p;
      integrating = life[2] >= life[5];
    }
    else if (!step.is_none())
    {
      res = step(wrench.ref);
      nb::sequence r = nb::borrow<nb::sequence>(res);
      if (nb::len(r) != 3)
        throw std::invalid_argument(name + ": force_step must return (F_d, integrating, gamma)");
      const Arr fd(r[0], "F_d");
      check_size(fd.size, 6, "F_d");
      fd_ref = fd.ref;
      Fd = fd.p;
      integrating = nb::cast<bool>(r[1]);
      gamma = nb::cast<double>(r[2]);
    }
    const double k_f = gains[4], k_i = gains[5], k_vf = gains[6], f_max = gains[7],
                 i_max = gains[8];
    const Vec6 xdot_t = T.transpose() * Eigen::Map<const Vec6>(twist.p);
    Vec6 out;
    for (Index i = 0; i < 6; ++i)
    {
      const bool force = sigma[i] == 0.0;
      const double e = Fd[i] - Fs[i];
      if (integrating && force)
        integral.p[i] = std::min(std::max(integral.p[i] + k_i * dt * e, -i_max), i_max);
      const double Lambda_t = T.col(i).dot(Lambda * T.col(i)); // (T6ᵀ Λ T6)_ii
      const double F_star = Fd[i] + k_f * e + integral.p[i] - k_vf * Lambda_t * xdot_t[i];
      force_command.p[i] = force ? std::min(std::max(F_star, -f_max), f_max) : 0.0;
      out[i] = force_command.p[i] + gamma * sigma[i] * Fs[i];
    }
    F.noalias() += T * out;
  }

  // The steady contact cycle (see above): true when it ran (time, t_state and cycle_force
  // written), false when the cycle is the state machine's own.
  template<class M, class V>
  bool steady_contact_cycle(const M & T, const V & Fs) const
  {
    if (!life.p || life[0] == 0.0)
      return false;
    double * L = life.p;
    const double d = L[8];
    const Eigen::Vector3d n = T.template block<3, 1>(0, normal_axis);
    const double f_n = d * Fs[normal_axis];
    const double v_n = d * n.dot(Eigen::Map<const Eigen::Vector3d>(twist.p));
    if (!(f_n >= L[6] && v_n <= L[7]))
      return false;
    L[1] += dt;
    L[2] += dt;
    const double s = L[5] == 0.0 ? 1.0 : std::min(1.0, L[2] / L[5]);
    for (Index i = 0; i < 6; ++i)
      cycle_force.p[i] = F_d[i];
    cycle_force.p[normal_axis] = d * (L[3] + s * (L[4] - L[3]));
    return true;
  }
};

// ------------------------------------------------------------------------------ ObjectTask
// One robot's level-1 task at the load it holds (cooperation/grasp.py ObjectTask, with its
// SplitWrenches): the load's operational point O through the robot's own grasp. Viewed: the
// grasp (p_fO (3), R_fO (9)), targets x_d, R_d, v_d, a_d, gains [k_p, k_v, k_p,rot, k_v,rot],
// the commander's F* and its flag [on], the split (rows (3k × n_b), gain (1), tensions, internal
// moments; or no rows) with the load's mass, inertia I_c (load axes) and p_L = −m g copied, and
// the outputs error, F_star, x, R, twist, p_flange, R_flange, Lambda, force, wrench, b, W.
// evaluate: r = R_f p_fO, x = p_f + r, R = R_f R_fO, J_o = [J_v − [r]× J_ω; J_ω],
// J̇_o q̇ = J̇ q̇ + [α × r + ω × (ω × r); 0] (α: the angular part of J̇ q̇), twist = J_o q̇;
// F* = the command, or a_d − k_p e − k_v (twist − v_d) with e = [x − x_d; log(R R_dᵀ)].
// blend (F = Λ_i F* + μ_i + p_i): Lambda, force ← Λ_i, F; with a split, in load axes
// b = [g Rᵀ (m a* + p_L); g (I_c Rᵀα* + Rᵀω × I_c Rᵀω); t; m_int], W = blocks of rows b rotated by
// R, wrench ← W[0:6]; F += wrench.
struct ObjectSpec : TaskSpec
{
  int frame = -1;
  Index nb = 0, nt = 0, nm = 0, k3 = 0;
  double mass = 0.0;
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();
  Eigen::Vector3d p_L = Eigen::Vector3d::Zero();
  View grasp_p, grasp_R, x_d, R_d, v_d, a_d, gains, commanding, command;
  View rows, gain, tensions, moments;
  View error, F_star, x, R, twist, p_flange, R_flange, Lambda, force, wrench, b, W;

  ObjectSpec(std::string name_, int frame_, nb::handle grasp_p_, nb::handle grasp_R_,
             nb::handle x_d_, nb::handle R_d_, nb::handle v_d_, nb::handle a_d_,
             nb::handle gains_, nb::handle commanding_, nb::handle command_, nb::handle error_,
             nb::handle F_star_, nb::handle x_, nb::handle R_, nb::handle twist_,
             nb::handle p_flange_, nb::handle R_flange_, nb::handle Lambda_, nb::handle force_,
             nb::handle wrench_, nb::handle rows_, double mass_, nb::handle inertia_,
             nb::handle p_L_, nb::handle gain_, nb::handle tensions_, nb::handle moments_,
             nb::handle b_, nb::handle W_)
  : TaskSpec(std::move(name_))
  , frame(frame_)
  , mass(mass_)
  , grasp_p(grasp_p_, "grasp_p", 3)
  , grasp_R(grasp_R_, "grasp_R", 9)
  , x_d(x_d_, "x_d", 3)
  , R_d(R_d_, "R_d", 9)
  , v_d(v_d_, "v_d", 6)
  , a_d(a_d_, "a_d", 6)
  , gains(gains_, "gains", 4)
  , commanding(commanding_, "commanding", 1)
  , command(command_, "command", 6)
  , error(error_, "error", 6, true)
  , F_star(F_star_, "F_star", 6, true)
  , x(x_, "x", 3, true)
  , R(R_, "R", 9, true)
  , twist(twist_, "twist", 6, true)
  , p_flange(p_flange_, "p_flange", 3, true)
  , R_flange(R_flange_, "R_flange", 9, true)
  , Lambda(Lambda_, "Lambda", 36, true)
  , force(force_, "force", 6, true)
  , wrench(wrench_, "wrench", 6, true)
  {
    if (rows_.is_none())
      return;
    tensions = View(tensions_, "tensions", -1);
    moments = View(moments_, "moments", -1);
    nt = tensions.size, nm = moments.size, nb = 6 + nt + nm;
    rows = View(rows_, "rows", -1);
    if (rows.size % (3 * nb) != 0 || rows.size < 6 * nb)
      throw std::invalid_argument("rows must be (3 k, 6 + tensions + moments), k ≥ 2");
    k3 = rows.size / nb;
    gain = View(gain_, "gain", 1);
    b = View(b_, "b", nb, true);
    W = View(W_, "W", k3, true);
    const Arr I(inertia_, "inertia", 2, 2), p(p_L_, "p_L");
    check_size(I.size, 9, "inertia");
    check_size(p.size, 3, "p_L");
    inertia = I.mat();
    p_L = p.vec();
  }

  void check(const State & s) const override { s.check_frame(frame); }

  using M3 = Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>;
  using CM3 = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>;

  void evaluate(State & s, RowMat & J, Vec & jdv, Vec & F) const override
  {
    const pin::Data::Matrix6x & J6 = s.jacobian(frame);
    const pin::SE3 oMf = s.pose(frame);
    const Eigen::Matrix3d & R_f = oMf.rotation();
    const Eigen::Vector3d r = R_f * grasp_p.v3(), xo = oMf.translation() + r;
    const Eigen::Matrix3d Ro = R_f * grasp_R.m3();
    J = J6;
    for (Index j = 0; j < J.cols(); ++j)
      J.block<3, 1>(0, j) -= r.cross(Eigen::Vector3d(J6.block<3, 1>(3, j)));
    const Vec6 jdv6 = s.jdot_v(frame);
    const Eigen::Vector3d omega = J6.bottomRows<3>() * s.v();
    jdv = jdv6;
    jdv.head<3>() += jdv6.tail<3>().cross(r) + omega.cross(omega.cross(r));
    const Vec6 tw = J * s.v();
    Eigen::Map<Eigen::Vector3d>(x.p) = xo;
    M3(R.p) = Ro;
    Eigen::Map<Vec6>(twist.p) = tw;
    Eigen::Map<Eigen::Vector3d>(p_flange.p) = oMf.translation();
    M3(R_flange.p) = R_f;
    if (commanding[0] != 0.0)
      F = Eigen::Map<const Vec6>(command.p);
    else
    {
      Vec6 e;
      e.head<3>() = xo - x_d.v3();
      e.tail<3>() = pin::log3(Eigen::Matrix3d(Ro * R_d.m3().transpose()));
      Eigen::Map<Vec6>(error.p) = e;
      F.resize(6);
      const Eigen::Map<const Vec6> vd(v_d.p), ad(a_d.p);
      F.head<3>() = ad.head<3>() - gains[0] * e.head<3>() - gains[1] * (tw.head<3>() - vd.head<3>());
      F.tail<3>() = ad.tail<3>() - gains[2] * e.tail<3>() - gains[3] * (tw.tail<3>() - vd.tail<3>());
    }
    Eigen::Map<Vec6>(F_star.p) = F;
  }

  bool blends() const override { return true; }

  void blend(State & s, Vec & F, const Mat & L, nb::handle) const override
  {
    if (L.rows() != 6 || L.cols() != 6 || F.size() != 6)
      s.fail(name, "an ObjectTask must be a level of its own (6 rows)");
    Eigen::Map<Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(Lambda.p) = L;
    Eigen::Map<Vec6>(force.p) = F;
    if (rows.p)
    {
      const CM3 Ro(R.p);
      const Eigen::Map<const Vec6> Fs(F_star.p), tw(twist.p);
      const Eigen::Vector3d alpha_b = Ro.transpose() * Fs.tail<3>(),
                            omega_b = Ro.transpose() * tw.tail<3>();
      const double g = gain[0];
      Eigen::Map<Vec> bb(b.p, nb);
      bb.head<3>() = g * (Ro.transpose() * (mass * Fs.head<3>() + p_L));
      bb.segment<3>(3) = g * (inertia * alpha_b + omega_b.cross(inertia * omega_b));
      bb.segment(6, nt) = tensions.vec();
      bb.segment(6 + nt, nm) = moments.vec();
      const Eigen::Map<const RowMat> Rows(rows.p, k3, nb);
      const Vec y = Rows * bb;
      for (Index i = 0; i < k3; i += 3)
        Eigen::Map<Eigen::Vector3d>(W.p + i) = Ro * y.segment<3>(i);
      Eigen::Map<Vec6>(wrench.p) = Eigen::Map<const Vec6>(W.p);
    }
    F += Eigen::Map<const Vec6>(wrench.p);
  }
};

// NominalPosture (behaviors/posture.py): ∇V = s ⊙ (q ⊖ q_nom).
struct NominalSpec : BehaviourSpec
{
  View q_nominal, stiffness;
  mutable Vec dq;
  NominalSpec(nb::handle q_nominal_, nb::handle stiffness_)
  : q_nominal(q_nominal_, "q_nominal", -1)
  , stiffness(stiffness_, "stiffness", -1)
  {
  }
  void check(const State & s) const override
  {
    check_size(q_nominal.size, s.model().nq, "q_nominal");
    check_size(stiffness.size, s.model().nv, "stiffness");
  }
  void add_gradient(State & s, Vec & grad) const override
  {
    dq.resize(s.model().nv);
    pin::difference(s.model(), q_nominal.vec(), s.q(), dq);
    grad.array() += stiffness.vec().array() * dq.array();
  }
};

// JointLimitAvoidance: ∇V_iv = s ⊙ [max(0, q_iq − upper_on) − max(0, lower_on − q_iq)].
struct LimitsSpec : BehaviourSpec
{
  std::vector<int64_t> iq, iv;
  View upper_on, lower_on, stiffness;
  LimitsSpec(nb::handle iq_, nb::handle iv_, nb::handle upper_on_, nb::handle lower_on_,
             nb::handle stiffness_)
  : iq(indices(iq_, "iq"))
  , iv(indices(iv_, "iv"))
  , upper_on(upper_on_, "upper_on", (Index)iq.size())
  , lower_on(lower_on_, "lower_on", (Index)iq.size())
  , stiffness(stiffness_, "stiffness", (Index)iq.size())
  {
    if (iq.size() != iv.size())
      throw std::invalid_argument("joint limits: iq and iv must have equal lengths");
  }
  void check(const State & s) const override
  {
    for (size_t i = 0; i < iq.size(); ++i)
      if (iq[i] < 0 || iq[i] >= s.model().nq || iv[i] < 0 || iv[i] >= s.model().nv)
        throw std::out_of_range("joint-limit index out of range");
  }
  void add_gradient(State & s, Vec & grad) const override
  {
    for (size_t i = 0; i < iq.size(); ++i)
    {
      const double qi = s.q()[iq[i]];
      const double over = std::max(0.0, qi - upper_on[(Index)i]),
                   under = std::max(0.0, lower_on[(Index)i] - qi);
      grad[iv[i]] += stiffness[(Index)i] * (over - under);
    }
  }
};

// BaseArmCoordination (behaviors/posture.py): with r = [R_bᵀ (p_e − p_b)]_xy, h = [R_bᵀ R_e u]_xy,
// ∇V = K_b (∂r/∂q)ᵀ (r − r_nom) + K_h (∂h/∂q)ᵀ (h − h_nom) + the arm's NominalPosture,
// ∂r/∂q = [R_bᵀ (J_e,lin − J_b,lin + [p_e − p_b]× J_b,ang)]_xy,
// ∂h/∂q = [−R_bᵀ [R_e u]× (J_e,ang − J_b,ang)]_xy. K = [K_b, K_h].
struct CoordinationSpec : BehaviourSpec
{
  int base_frame = -1, effector_frame = -1;
  View u, r_nominal, h_nominal, K;
  nb::object arm_obj;
  NominalSpec * arm = nullptr;
  mutable pin::Data::Matrix6x Jb;
  mutable pin::Data::Matrix3x D3, H3;
  CoordinationSpec(int base_frame_, int effector_frame_, nb::handle u_, nb::handle r_nominal_,
                   nb::handle h_nominal_, nb::handle K_, nb::handle arm_)
  : base_frame(base_frame_)
  , effector_frame(effector_frame_)
  , u(u_, "u", 3)
  , r_nominal(r_nominal_, "r_nominal", 2)
  , h_nominal(h_nominal_, "h_nominal", 2)
  , K(K_, "K", 2)
  , arm_obj(nb::borrow(arm_))
  , arm(nb::cast<NominalSpec *>(arm_))
  {
  }
  void check(const State & s) const override
  {
    s.check_frame(base_frame);
    s.check_frame(effector_frame);
    arm->check(s);
  }
  void add_gradient(State & s, Vec & grad) const override
  {
    Jb = s.jacobian(base_frame);
    const pin::Data::Matrix6x & Je = s.jacobian(effector_frame);
    D3.resize(3, Je.cols());
    H3.resize(3, Je.cols());
    const pin::SE3 oMb = s.pose(base_frame), oMe = s.pose(effector_frame);
    const Eigen::Matrix3d RbT = oMb.rotation().transpose();
    const Eigen::Vector3d d = oMe.translation() - oMb.translation(), w = oMe.rotation() * u.v3();
    D3.noalias() = RbT * (Je.topRows<3>() - Jb.topRows<3>() + pin::skew(d) * Jb.bottomRows<3>());
    H3.noalias() = -RbT * (pin::skew(w) * (Je.bottomRows<3>() - Jb.bottomRows<3>()));
    const Eigen::Vector2d er = (RbT * d).head<2>() - Eigen::Vector2d(r_nominal[0], r_nominal[1]);
    const Eigen::Vector2d eh = (RbT * w).head<2>() - Eigen::Vector2d(h_nominal[0], h_nominal[1]);
    grad.noalias() += K[0] * (D3.topRows<2>().transpose() * er);
    grad.noalias() += K[1] * (H3.topRows<2>().transpose() * eh);
    arm->add_gradient(s, grad);
  }
};

// SelfCollisionAvoidance (behaviors/humanoid.py): per capsule its frame and end points (frame
// coordinates, m); per pair the two capsules, r_1 + r_2 and the bounding-sphere radii sum (m);
// d0 (1) and the pairs' stiffness K_p (P) viewed. For each pair within reach of d0 (bounding
// spheres), d = ‖c_1 − c_2‖ − r_1 − r_2 from the capsules' closest axis points; with d < d0,
// n = (c_1 − c_2)/‖c_1 − c_2‖ and w = K_p (d0 − d) (N): the wrenches ±[w n; w (c − o) × n] on
// the two bodies, and ∇V −= Σ_bodies J_bodyᵀ W_body.
struct SelfCollisionSpec : BehaviourSpec
{
  std::string name;
  std::vector<int> frames, pi, pj;
  std::vector<Eigen::Vector3d> a_local, b_local;
  Vec radius_sum, bound_sum;
  View d0, stiffness;
  mutable std::vector<Eigen::Vector3d> A, B, o;
  mutable std::vector<Vec6> W;
  mutable std::vector<char> used;

  SelfCollisionSpec(std::string name_, nb::handle frames_, nb::handle a_local_,
                    nb::handle b_local_, nb::handle i_, nb::handle j_, nb::handle radius_sum_,
                    nb::handle bound_sum_, nb::handle d0_, nb::handle stiffness_)
  : name(std::move(name_))
  , a_local(points(a_local_, "a_local"))
  , b_local(points(b_local_, "b_local"))
  , d0(d0_, "d0", 1)
  {
    for (int64_t f : indices(frames_, "frames"))
      frames.push_back((int)f);
    for (int64_t x : indices(i_, "i"))
      pi.push_back((int)x);
    for (int64_t x : indices(j_, "j"))
      pj.push_back((int)x);
    const Arr rs(radius_sum_, "radius_sum"), bs(bound_sum_, "bound_sum");
    radius_sum = rs.vec();
    bound_sum = bs.vec();
    const size_t G = frames.size(), P = pi.size();
    stiffness = View(stiffness_, "stiffness", (Index)P);
    if (a_local.size() != G || b_local.size() != G || pj.size() != P || (size_t)rs.size != P
        || (size_t)bs.size != P)
      throw std::invalid_argument("self-collision: inconsistent capsule/pair arrays");
    for (size_t p = 0; p < P; ++p)
      if (pi[p] < 0 || (size_t)pi[p] >= G || pj[p] < 0 || (size_t)pj[p] >= G)
        throw std::out_of_range("self-collision: capsule index out of range");
  }
  void check(const State & s) const override
  {
    for (int f : frames)
      s.check_frame(f);
  }
  // The capsules' end points A, B and their bodies' origins o in the world (m).
  void capsule_points(const State & s) const
  {
    const size_t G = frames.size();
    A.resize(G);
    B.resize(G);
    o.resize(G);
    for (size_t g = 0; g < G; ++g)
    {
      const pin::SE3 oMf = s.pose(frames[g]);
      o[g] = oMf.translation();
      A[g] = oMf.rotation() * a_local[g] + o[g];
      B[g] = oMf.rotation() * b_local[g] + o[g];
    }
  }
  // SelfCollisionAvoidance.distances: ‖c_1 − c_2‖ − r_1 − r_2 (m) of every pair.
  nb::object distances(const State & s) const
  {
    check(s);
    capsule_points(s);
    const size_t P = pi.size();
    double * out;
    nb::object d = np_empty((Index)P, -1, out);
    Eigen::Vector3d c1, c2;
    for (size_t p = 0; p < P; ++p)
    {
      segment_closest(A[pi[p]], B[pi[p]], A[pj[p]], B[pj[p]], c1, c2);
      const Eigen::Vector3d e = c1 - c2;
      out[p] = std::sqrt(e.dot(e)) - radius_sum[(Index)p];
    }
    return d;
  }
  void add_gradient(State & s, Vec & grad) const override
  {
    const double d_0 = d0[0];
    const size_t G = frames.size(), P = pi.size();
    capsule_points(s);
    W.assign(G, Vec6::Zero());
    used.assign(G, 0);
    Eigen::Vector3d c1, c2;
    for (size_t p = 0; p < P; ++p)
    {
      const int i = pi[p], j = pj[p];
      const Eigen::Vector3d delta = (A[i] + B[i]) - (A[j] + B[j]);
      const double reach = 2.0 * (bound_sum[(Index)p] + d_0);
      if (!(delta.dot(delta) < reach * reach))
        continue;
      segment_closest(A[i], B[i], A[j], B[j], c1, c2);
      const Eigen::Vector3d e = c1 - c2;
      const double dist = std::sqrt(e.dot(e)), d = dist - radius_sum[(Index)p];
      if (!(d < d_0))
        continue;
      const Eigen::Vector3d n = dist > 1e-12 ? Eigen::Vector3d(e / std::max(dist, 1e-12))
                                             : Eigen::Vector3d(0.0, 0.0, 1.0);
      const double wk = stiffness[(Index)p] * (d_0 - d);
      W[i].head<3>() += wk * n;
      W[i].tail<3>() += wk * (c1 - o[i]).cross(n);
      W[j].head<3>() -= wk * n;
      W[j].tail<3>() -= wk * (c2 - o[j]).cross(n);
      used[i] = used[j] = 1;
    }
    for (size_t g = 0; g < G; ++g)
      if (used[g])
        grad.noalias() -= s.jacobian(frames[g]).transpose() * W[g];
  }
};

// UprightTorso: ∇V = −K J_ωᵀ (u × e_up), u = R e_axis; up (3), K (1).
struct UprightSpec : BehaviourSpec
{
  int frame = -1, axis = 0;
  View up, K;
  UprightSpec(int frame_, int axis_, nb::handle up_, nb::handle K_)
  : frame(frame_)
  , axis(axis_)
  , up(up_, "up", 3)
  , K(K_, "K", 1)
  {
    check_axis(axis);
  }
  void check(const State & s) const override { s.check_frame(frame); }
  void add_gradient(State & s, Vec & grad) const override
  {
    const Eigen::Vector3d u = s.pose(frame).rotation().col(axis);
    grad.noalias() -= K[0] * (s.jacobian(frame).bottomRows<3>().transpose() * u.cross(up.v3()));
  }
};

// Gaze: ∇V = −K [J_ωᵀ (u × d̂) − J_vᵀ (I − d̂ d̂ᵀ) u / ρ]; target (3), K (1).
struct GazeSpec : BehaviourSpec
{
  std::string name;
  int frame = -1, axis = 0;
  View target, K;
  GazeSpec(std::string name_, int frame_, int axis_, nb::handle target_, nb::handle K_)
  : name(std::move(name_))
  , frame(frame_)
  , axis(axis_)
  , target(target_, "target", 3)
  , K(K_, "K", 1)
  {
    check_axis(axis);
  }
  void check(const State & s) const override { s.check_frame(frame); }
  void add_gradient(State & s, Vec & grad) const override
  {
    const pin::SE3 oMf = s.pose(frame);
    const Eigen::Vector3d r = target.v3() - oMf.translation(), u = oMf.rotation().col(axis);
    const double rho = r.norm();
    if (rho < 1e-6)
      s.fail(name, "target is at the eye point");
    const Eigen::Vector3d d = r / rho, w_lin = (u - d * d.dot(u)) / rho;
    const pin::Data::Matrix6x & J6 = s.jacobian(frame);
    grad.noalias() -= K[0] * (J6.bottomRows<3>().transpose() * u.cross(d));
    grad.noalias() += K[0] * (J6.topRows<3>().transpose() * w_lin);
  }
};

// The posture task (tasks/posture.py), a joint-space level: ∇V = Σ_b ∇V_b (in the behaviours'
// order), Γ_posture = −∇V − k_v ⊙ diag(A) ⊙ q̇ with k_v (1 or nv) viewed; gradient (nv) and
// torque (nv) are filled. behaviours: BehaviourSpec objects or Python callables returning ∇V_b.
struct PostureSpec
{
  std::string name;
  View kv, gradient, torque;
  std::vector<nb::object> behaviours;
  PostureSpec(std::string name_, nb::handle kv_, nb::handle gradient_, nb::handle torque_,
              nb::sequence behaviours_)
  : name(std::move(name_))
  , kv(kv_, "kv", -1)
  , gradient(gradient_, "gradient", -1, true)
  , torque(torque_, "torque", -1, true)
  {
    for (nb::handle b : behaviours_)
      behaviours.push_back(nb::borrow(b));
  }
  template<class F>
  void for_each_object(F && f)
  {
    for (nb::object & o : behaviours)
      f(o);
  }
};

// One operational-space priority level: its parts (TaskSpec objects, or Python callables
// returning (J, J̇ q̇, F*)) stacked, and hook(F, Λ, sensors) -> F or None.
struct TaskLevel
{
  std::vector<nb::object> parts;
  nb::object hook;
  TaskLevel(nb::sequence parts_, nb::handle hook_)
  : hook(nb::borrow(hook_))
  {
    for (nb::handle p : parts_)
      parts.push_back(nb::borrow(p));
    if (parts.empty())
      throw std::invalid_argument("a level needs at least one task");
  }
  template<class F>
  void for_each_object(F && f)
  {
    for (nb::object & o : parts)
      f(o);
    f(hook);
  }
};

namespace {

// A part of a level, resolved once: its spec or callable, and its last (J, J̇ q̇, F*).
struct Part
{
  const TaskSpec * spec = nullptr; // else `compute`, a Python callable
  nb::handle compute;
  RowMat J;
  Vec jdv, F;
};

struct Behaviour
{
  const BehaviourSpec * spec = nullptr; // else `gradient`, a Python callable
  nb::handle gradient;
};

struct Level
{
  PostureSpec * posture = nullptr; // else a TaskLevel
  nb::handle hook;                 // None or hook(F, Λ, sensors) -> F (unified motion/force)
  const TaskSpec * blender = nullptr; // or a part's compiled force mixing (TaskSpec::blend)
  std::vector<Part> parts;
  std::vector<Behaviour> behaviours;
};

} // namespace

// A controller's hierarchy for the kernel (built by opspace.control from the tasks' compiled
// forms): levels in priority order (TaskLevel or PostureSpec), checked once against the model
// (frame ids, array sizes). `watch`: the Python lists the plan was built from (the controller's
// tasks, a stack's tasks, a posture's behaviours); when one's contents change the plan is stale
// and Kernel::cycle returns None (the controller then builds a new one).
struct Plan
{
  std::vector<Level> levels;
  std::vector<nb::object> held; // the level objects (they hold the specs, which hold the views)
  bool last_posture = false;
  nb::object config_error;
  struct Watch
  {
    nb::object list;
    std::vector<PyObject *> items;
  };
  std::vector<Watch> watched;

  Plan(const KernelModel & km, nb::sequence levels_, nb::sequence watch, nb::handle error_type)
  : config_error(nb::borrow(error_type))
  {
    const State s(km); // for the checks
    const Index nv = km.model.nv;
    for (nb::handle lo : levels_)
    {
      held.push_back(nb::borrow(lo));
      Level L;
      if (nb::isinstance<PostureSpec>(lo))
      {
        PostureSpec * p = nb::cast<PostureSpec *>(lo);
        L.posture = p;
        L.hook = nb::none();
        if (p->kv.size != 1)
          check_size(p->kv.size, nv, "posture kv");
        check_size(p->gradient.size, nv, "posture gradient");
        check_size(p->torque.size, nv, "posture torque");
        for (const nb::object & bo : p->behaviours)
        {
          Behaviour b;
          if (nb::isinstance<BehaviourSpec>(bo))
          {
            b.spec = nb::cast<BehaviourSpec *>(bo);
            b.spec->check(s);
          }
          else if (PyCallable_Check(bo.ptr()))
            b.gradient = bo;
          else
            throw nb::type_error("a posture's behaviour must be a behaviour spec or a callable");
          L.behaviours.push_back(b);
        }
      }
      else if (nb::isinstance<TaskLevel>(lo))
      {
        TaskLevel * t = nb::cast<TaskLevel *>(lo);
        L.hook = t->hook;
        if (nb::isinstance<TaskSpec>(t->hook))
        {
          L.blender = nb::cast<const TaskSpec *>(t->hook);
          if (!L.blender->blends())
            throw nb::type_error("a level's hook must be a callable or a spec that blends force");
          L.hook = nb::none();
        }
        for (const nb::object & po : t->parts)
        {
          Part p;
          if (nb::isinstance<TaskSpec>(po))
          {
            p.spec = nb::cast<TaskSpec *>(po);
            p.spec->check(s);
          }
          else if (PyCallable_Check(po.ptr()))
            p.compute = po;
          else
            throw nb::type_error("a level's part must be a task spec or a callable");
          L.parts.push_back(std::move(p));
        }
      }
      else
        throw nb::type_error("a plan's level must be a TaskLevel or a PostureSpec");
      levels.push_back(std::move(L));
    }
    last_posture = !levels.empty() && levels.back().posture != nullptr;
    for (nb::handle l : watch)
    {
      if (!PyList_Check(l.ptr()))
        throw nb::type_error("watch: lists only");
      Watch w{nb::borrow(l), {}};
      for (Py_ssize_t i = 0; i < PyList_GET_SIZE(l.ptr()); ++i)
        w.items.push_back(PyList_GET_ITEM(l.ptr(), i));
      watched.push_back(std::move(w));
    }
  }

  // True while every watched list holds the same objects as when the plan was built.
  bool current() const
  {
    for (const Watch & w : watched)
    {
      if (!w.list.is_valid())
        return false; // cleared by the garbage collector
      PyObject * l = w.list.ptr();
      if ((size_t)PyList_GET_SIZE(l) != w.items.size())
        return false;
      for (size_t i = 0; i < w.items.size(); ++i)
        if (PyList_GET_ITEM(l, (Py_ssize_t)i) != w.items[i])
          return false;
    }
    return true;
  }

  // Every Python object the plan holds (for the garbage collector: a force hook may refer to the
  // controller, whose attribute holds the plan).
  template<class F>
  void for_each_object(F && f)
  {
    f(config_error);
    for (nb::object & o : held)
      f(o);
    for (Watch & w : watched)
      f(w.list);
  }
};

// ------------------------------------------------------------------------------ the kernel
// The per-state part (one per RobotData): pinocchio::Data and every work buffer.
class Kernel : public State
{
public:
  explicit Kernel(const KernelModel & km)
  : State(km)
  {
    const Index nv = model_.nv;
    b_.setZero(nv);
    acc_.setZero(nv);
    Gamma_.setZero(nv);
    tmp_.setZero(nv);
    I_.setIdentity(nv, nv);
    compute();
  }

  int nq() const { return model_.nq; }
  int nv() const { return model_.nv; }

  // RobotData.update. q and v must be float64 numpy arrays (TypeError otherwise: the backend then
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
  nb::object q_view() { return np_view(q_.data(), model_.nq, -1, nb::find(this)); }
  nb::object v_view() { return np_view(v_.data(), model_.nv, -1, nb::find(this)); }

  // Frames: Jacobian (6 × nv, [linear; angular], LOCAL_WORLD_ALIGNED), pose, J̇ q̇ ----------------
  nb::object frame_jacobian(int fid) { return np_matrix(jacobian(fid)); }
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
    jacobian(fid);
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
    config_error_ = plan.config_error;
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
      evaluate_level(L, w);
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
        times_Minv(J, w.JMinv);
        w.scale = J.cwiseProduct(w.JMinv).rowwise().sum();
        scale = &w.scale;
        // J_{k|p} A⁻¹ = J_k A⁻¹ − Σ_i (J_k J̄_{i|p}) (J_{i|p} A⁻¹)
        if (zero)
        {
          w.Jp.setZero();
          w.JpMinv.setZero(m, nv);
        }
        else
        {
          w.JpMinv = w.JMinv;
          for (size_t i : ops_)
          {
            product(JJ_, J, work_[i].JbarT.transpose());
            product(w.Jp, JJ_, work_[i].Jp, -1.0);
            product(w.JpMinv, JJ_, work_[i].JpMinv, -1.0);
          }
        }
      }
      else
        times_Minv(w.Jp, w.JpMinv);
      product(w.Li, w.JpMinv, w.Jp.transpose());
      symmetrize(w.Li);
      w.inv.compute(w.Li, rcond, scale, false);
      const Mat & Lambda = w.inv.Lambda;
      w.rhs.noalias() -= J * acc_; // F_k = Λ_{k|p} (F*_k − J_k a_{k−1} − J̇_k q̇)
      w.F.noalias() = Lambda * w.rhs;
      if (L.blender)
        L.blender->blend(*this, w.F, Lambda, sensors);
      else if (!L.hook.is_none())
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

  // SelfCollisionAvoidance.distances at the kernel's state, from its compiled form.
  nb::object capsule_distances(const SelfCollisionSpec & s) const { return s.distances(*this); }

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
  void evaluate_level(Level & L, LevelWork & w)
  {
    const Index nv = model_.nv;
    if (L.posture)
    {
      posture(L, w);
      w.identity = true;
      w.m = nv;
      return;
    }
    Index m = 0;
    for (Part & p : L.parts)
    {
      if (p.spec)
        p.spec->evaluate(*this, p.J, p.jdv, p.F);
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
      w.identity = !p.spec && m == nv && (p.J.array() == I_.array()).all();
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
  }

 private:
  // A task without a compiled form: its own compute() -> (J, J̇ q̇, F*).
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
  }

  // Posture task (tasks/posture.py): ∇V = Σ_b ∇V_b (in the behaviours' order),
  // Γ_posture = −∇V − k_v ⊙ diag(A) ⊙ q̇, F* = A⁻¹ Γ_posture (J = I, J̇ q̇ = 0).
  void posture(const Level & L, LevelWork & w)
  {
    const Index nv = model_.nv;
    const PostureSpec & s = *L.posture;
    grad_.setZero(nv);
    for (const Behaviour & b : L.behaviours)
    {
      if (b.spec)
        b.spec->add_gradient(*this, grad_);
      else
      {
        const Arr g(b.gradient(), "gradient");
        check_size(g.size, nv, "gradient");
        grad_ += g.vec();
      }
    }
    w.torque.resize(nv);
    for (Index i = 0; i < nv; ++i)
      w.torque[i] = -grad_[i] - s.kv[s.kv.size == 1 ? 0 : i] * data_.M(i, i) * v_[i];
    w.Fs.noalias() = data_.Minv * w.torque;
    w.jdv.setZero(nv);
    s.gradient.vec() = grad_;
    s.torque.vec() = w.torque;
  }

  static bool is_float64(nb::handle h)
  {
    return PyArray_Check(h.ptr())
           && PyArray_TYPE(reinterpret_cast<PyArrayObject *>(h.ptr())) == NPY_DOUBLE;
  }

  // Everything that depends on (q_, v_).
  void compute()
  {
    // One pass each way (update_state): A (upper triangle), b + g, world joint Jacobians
    // (data.J), placements (oMi), composite inertias (oYcrb) and data.a = the spatial
    // accelerations at q̈ = 0 without gravity, so J̇ q̇ needs no second kinematics pass.
    update_state(model_, data_, q_, v_);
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

  static void symmetrize(Mat & A) // A ← (A + Aᵀ) / 2, in place
  {
    for (Index j = 0; j < A.cols(); ++j)
      for (Index i = 0; i < j; ++i)
        A(i, j) = A(j, i) = 0.5 * (A(i, j) + A(j, i));
  }

  // out = J A⁻¹. A frame's Jacobian is zero outside its joint's support: when most of J is
  // zero, row r of out is Σ_c J_rc (row c of A⁻¹) over J's non-zero entries only (row c of A⁻¹
  // is its column c, contiguous: A⁻¹ is symmetric).
  void times_Minv(const RowMat & J, RowMat & out) const
  {
    const Index m = J.rows(), nv = model_.nv;
    if (10 * (J.array() != 0.0).count() > 6 * m * nv)
    {
      product(out, J, data_.Minv);
      return;
    }
    out.setZero(m, nv);
    const double * Minv = data_.Minv.data();
    for (Index r = 0; r < m; ++r)
    {
      const double * Jr = J.data() + r * nv;
      double * o = out.data() + r * nv;
      for (Index c = 0; c < nv; ++c)
        if (Jr[c] != 0.0)
        {
          const double a = Jr[c], * row = Minv + c * nv;
          for (Index j = 0; j < nv; ++j)
            o[j] += a * row[j];
        }
    }
  }

  Vec b_, acc_, Gamma_, tmp_, grad_;
  Mat I_;
  std::vector<size_t> ops_;
  RowMat JJ_;
  Vec nul_, small_;
  RowMat os_J_;
  Vec os_jdv_;
  LevelWork os_;
  std::vector<LevelWork> work_;
};

// Plans and task levels take part in Python's garbage collection (a force hook may refer to the
// controller that holds the plan).
template<class T>
int gc_traverse(PyObject * self, visitproc visit, void * arg)
{
  Py_VISIT(Py_TYPE(self));
  if (!nb::inst_ready(self))
    return 0;
  int r = 0;
  nb::inst_ptr<T>(self)->for_each_object([&](nb::object & o) {
    if (!r && o.is_valid())
      r = visit(o.ptr(), arg);
  });
  return r;
}

template<class T>
int gc_clear(PyObject * self)
{
  nb::inst_ptr<T>(self)->for_each_object([](nb::object & o) { o = nb::object(); });
  return 0;
}

PyType_Slot plan_slots[] = {{Py_tp_traverse, (void *)gc_traverse<Plan>},
                            {Py_tp_clear, (void *)gc_clear<Plan>},
                            {0, nullptr}};
// ------------------------------------------------------------------------------ reflexes
// The servo-cycle checks of the reflexes on the controller's output (Reflexes.apply,
// src/opspace/safety.py, the readable definition): ReflexSpec views the Reflexes' own arrays
// and its step() is their common cycle, in one call:
// - velocity limits: |q̇_i| > q̇_max,i is a violation; a task error above err_max too;
// - torque-rate limit: Γ ← min(max(Γ, lo), hi) with the band [lo, hi] = Γ_{k−1} ∓ Γ̇_max dt of
//   the previous cycle's torque (none on the first cycle); then the band of the next cycle.
// It returns the torques to send — tau itself when no reflex acts, else a new array — or None
// when the reference must run this cycle instead: a violation (a protective stop begins), the
// first cycle of a torque-rate-limiting episode (its event names the coordinates), or inputs
// this path does not take (not float64 C-contiguous vectors of the model's sizes, non-finite:
// the reference raises its StateError). On None nothing was written.
struct ReflexSpec
{
  Index nq = 0, nv = 0;
  View tau_step, v_max; // (nv,) or size 0: that reflex off
  View lo, hi;          // (nv,) the band of the previous torque (written)
  View state;           // (3,): has_prev (0/1), limiting (0/1), limited_steps (written)
  double err_max = 0.0;
  bool has_err_max = false;

  ReflexSpec(Index nq_, Index nv_, nb::handle tau_step_, nb::handle v_max_, nb::handle lo_,
             nb::handle hi_, nb::handle state_, nb::handle err_max_)
  : nq(nq_)
  , nv(nv_)
  {
    if (!tau_step_.is_none())
      tau_step = View(tau_step_, "tau_step", nv);
    if (!v_max_.is_none())
      v_max = View(v_max_, "v_max", nv);
    lo = View(lo_, "lo", nv, true);
    hi = View(hi_, "hi", nv, true);
    state = View(state_, "state", 3, true);
    if (!err_max_.is_none())
    {
      has_err_max = true;
      err_max = nb::cast<double>(err_max_);
    }
  }

  // a float64, C-contiguous, aligned vector of n entries, all finite
  static const double * finite_input(nb::handle h, Index n)
  {
    PyObject * o = h.ptr();
    auto * a = reinterpret_cast<PyArrayObject *>(o);
    if (
      !PyArray_Check(o) || PyArray_TYPE(a) != NPY_DOUBLE || PyArray_NDIM(a) != 1
      || PyArray_DIM(a, 0) != n || !PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISALIGNED(a))
      return nullptr;
    const double * p = static_cast<const double *>(PyArray_DATA(a));
    for (Index i = 0; i < n; ++i)
      if (!std::isfinite(p[i]))
        return nullptr;
    return p;
  }

  nb::object step(nb::handle q, nb::handle v, nb::handle tau, double err)
  {
    const double * pq = finite_input(q, nq);
    const double * pv = finite_input(v, nv);
    const double * pt = finite_input(tau, nv);
    if (!pq || !pv || !pt)
      return nb::none();
    if (v_max.size)
      for (Index i = 0; i < nv; ++i)
        if (std::fabs(pv[i]) > v_max[i])
          return nb::none(); // a velocity violation: a protective stop
    if (has_err_max && !(err <= err_max))
      return nb::none(); // a tracking-error violation (NaN too)
    double * st = state.p;
    nb::object out = nb::borrow(tau);
    if (tau_step.size)
    {
      const double * src = pt;
      if (st[0] != 0.0)
      { // the band of the previous torque
        bool acting = false;
        for (Index i = 0; i < nv && !acting; ++i)
          acting = pt[i] < lo[i] || pt[i] > hi[i];
        if (acting && st[1] == 0.0)
          return nb::none(); // an episode begins: the reference records its event
        if (acting)
        {
          double * d;
          out = np_empty(nv, -1, d);
          for (Index i = 0; i < nv; ++i)
            d[i] = std::min(std::max(pt[i], lo[i]), hi[i]);
          src = d;
          st[2] += 1.0;
        }
        st[1] = acting ? 1.0 : 0.0;
      }
      for (Index i = 0; i < nv; ++i)
      { // the band of the next cycle
        lo.p[i] = src[i] - tau_step[i];
        hi.p[i] = src[i] + tau_step[i];
      }
    }
    st[0] = 1.0;
    return out;
  }
};

void bind_reflexes(nb::module_ & m)
{
  nb::class_<ReflexSpec>(m, "ReflexSpec", "the reflexes' servo-cycle checks (opspace.safety)")
    .def(nb::init<Index, Index, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle>(),
         nb::arg("nq"), nb::arg("nv"), nb::arg("tau_step").none(), nb::arg("v_max").none(),
         nb::arg("lo"), nb::arg("hi"), nb::arg("state"), nb::arg("err_max").none())
    .def("step", &ReflexSpec::step, nb::arg("q"), nb::arg("v"), nb::arg("tau"), nb::arg("err"));
}
// ------------------------------------------------------------------------------ end reflexes
// ------------------------------------------------------------------------------ observer
// One servo period of a carrying robot's disturbance observer (DisturbanceObserver.observe,
// src/opspace/cooperation/observer.py, the readable definition): ObserverSpec views the
// observer's own arrays (its estimate d̂ and the last period's A, b + g, J_f, Γ, q̇, held flag)
// and its step() is that method, in one call, at the kernel's current state:
//   r = A_{k−1} (q̇_k − q̇_{k−1}) / dt + (b + g)_{k−1} − Γ_{k−1} + J_{f,k−1}ᵀ W_k  (when held),
//   d̂ ← clip(d̂ + ω dt (r − d̂), ±limit),  Γ = clip(Γ_ctl − d̂, ±tau_limit),
// then this state's A, b + g, J_f (frame fid), Γ and q̇ are kept for the next period. It returns
// Γ (a new array), or None when the reference must run instead (inputs that are not finite
// float64 C-contiguous vectors of the right sizes: the reference converts or raises); on None
// nothing was written.
struct ObserverSpec
{
  Index nv = 0;
  double w_dt = 0.0, dt = 0.0;
  View limit, d, A, nle, J, tau, v, held; // held: (1,) 0/1

  ObserverSpec(Index nv_, double w_dt_, double dt_, nb::handle limit_, nb::handle d_,
               nb::handle A_, nb::handle nle_, nb::handle J_, nb::handle tau_, nb::handle v_,
               nb::handle held_)
  : nv(nv_)
  , w_dt(w_dt_)
  , dt(dt_)
  {
    limit = View(limit_, "limit", nv);
    d = View(d_, "d", nv, true);
    A = View(A_, "A", nv * nv, true);
    nle = View(nle_, "nle", nv, true);
    J = View(J_, "J", 6 * nv, true);
    tau = View(tau_, "tau", nv, true);
    v = View(v_, "v", nv, true);
    held = View(held_, "held", 1, true);
  }

  nb::object step(Kernel & s, int fid, nb::handle v_now, nb::handle tau_ctl, nb::handle wrench,
                  nb::handle tau_limit)
  {
    const double * pv = ReflexSpec::finite_input(v_now, nv);
    const double * pt = ReflexSpec::finite_input(tau_ctl, nv);
    const double * pw = ReflexSpec::finite_input(wrench, 6);
    const double * pl = ReflexSpec::finite_input(tau_limit, nv);
    if (!pv || !pt || !pw || !pl || s.nv() != nv)
      return nb::none();
    s.check_frame(fid);
    using RowMap = Eigen::Map<RowMat>;
    Eigen::Map<Vec> dh(d.p, nv);
    const Eigen::Map<const Vec> vk(pv, nv);
    if (held.p[0] != 0.0)
    {
      const Vec r = RowMap(A.p, nv, nv) * ((vk - v.vec()) / dt) + nle.vec() - tau.vec()
                    + RowMap(J.p, 6, nv).transpose() * Eigen::Map<const Vec6>(pw);
      dh += w_dt * (r - dh);
      for (Index i = 0; i < nv; ++i)
        dh[i] = std::min(std::max(dh[i], -limit[i]), limit[i]);
    }
    double * out_p;
    nb::object out = np_empty(nv, -1, out_p);
    for (Index i = 0; i < nv; ++i)
      out_p[i] = std::min(std::max(pt[i] - dh[i], -pl[i]), pl[i]);
    // this state's A (the bytes of the kernel's A: symmetric, so row- or column-major alike),
    // b + g, J_f, the torques sent and q̇
    State & st = s; // (Kernel's M(), nle() are the numpy views)
    std::copy(st.M().data(), st.M().data() + nv * nv, A.p);
    nle.vec() = st.nle();
    RowMap(J.p, 6, nv) = st.jacobian(fid);
    std::copy(out_p, out_p + nv, tau.p);
    std::copy(pv, pv + nv, v.p);
    held.p[0] = 1.0;
    return out;
  }
};

void bind_observer(nb::module_ & m)
{
  nb::class_<ObserverSpec>(m, "ObserverSpec",
                           "a carrying robot's disturbance observer (opspace.cooperation.observer)")
    .def(nb::init<Index, double, double, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle>(),
         nb::arg("nv"), nb::arg("w_dt"), nb::arg("dt"), nb::arg("limit"), nb::arg("d"),
         nb::arg("A"), nb::arg("nle"), nb::arg("J"), nb::arg("tau"), nb::arg("v"),
         nb::arg("held"))
    .def("step", &ObserverSpec::step, nb::arg("kernel"), nb::arg("frame"), nb::arg("v"),
         nb::arg("tau_ctl"), nb::arg("wrench"), nb::arg("tau_limit"));
}
// ------------------------------------------------------------------------------ end observer

PyType_Slot level_slots[] = {{Py_tp_traverse, (void *)gc_traverse<TaskLevel>},
                             {Py_tp_clear, (void *)gc_clear<TaskLevel>},
                             {0, nullptr}};
PyType_Slot hybrid_slots[] = {{Py_tp_traverse, (void *)gc_traverse<HybridSpec>},
                              {Py_tp_clear, (void *)gc_clear<HybridSpec>},
                              {0, nullptr}};
PyType_Slot posture_slots[] = {{Py_tp_traverse, (void *)gc_traverse<PostureSpec>},
                               {Py_tp_clear, (void *)gc_clear<PostureSpec>},
                               {0, nullptr}};

NB_MODULE(_kernel, m)
{
  if (PyArray_ImportNumPyAPI() < 0)
    throw nb::python_error();
  m.doc() = "opspace compiled kernel: model quantities, operational space, prioritized control "
            "(see opspace.backend)";
  m.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;

  nb::class_<KernelModel>(m, "Model", "pinocchio::Model of an MJCF or URDF file, armature set")
    .def_static("from_mjcf", &KernelModel::from_mjcf, nb::arg("path"), nb::arg("armature"))
    .def_static("from_urdf", &KernelModel::from_urdf, nb::arg("path"), nb::arg("floating_base"),
                nb::arg("armature"))
    .def_prop_ro("nq", [](const KernelModel & km) { return km.model.nq; })
    .def_prop_ro("nv", [](const KernelModel & km) { return km.model.nv; })
    .def("frame_names", &KernelModel::frame_names);

  // The seam: the compiled forms of tasks and behaviours (docs/architecture.md).
  nb::class_<TaskSpec>(m, "TaskSpec", "base of the compiled forms of tasks")
    .def_ro("name", &TaskSpec::name)
    .def_prop_ro("blends_force", &TaskSpec::blends); // its own force mixing: the level's hook
  nb::class_<BehaviourSpec>(m, "BehaviourSpec", "base of the compiled forms of behaviours");
  nb::class_<FrameTaskSpec, TaskSpec>(m, "FrameTaskSpec", "a frame task (position, orientation or pose)")
    .def(nb::init<std::string, int, int, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle, nb::handle>(),
         nb::arg("name"), nb::arg("frame"), nb::arg("which"), nb::arg("x_d").none(),
         nb::arg("xd_d").none(), nb::arg("xdd_d").none(), nb::arg("gains_pos").none(),
         nb::arg("R_d").none(), nb::arg("w_d").none(), nb::arg("wd_d").none(),
         nb::arg("gains_rot").none(), nb::arg("error"));
  nb::class_<PointingSpec, TaskSpec>(m, "PointingSpec", "a pointing task")
    .def(nb::init<std::string, int, int, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle>(),
         nb::arg("name"), nb::arg("frame"), nb::arg("axis"), nb::arg("point"),
         nb::arg("velocity"), nb::arg("direction"), nb::arg("aim"), nb::arg("gains"),
         nb::arg("error"), nb::arg("angle"));
  nb::class_<ConfigurationSpec, TaskSpec>(m, "ConfigurationSpec",
                                          "a joint-space task (the strip's base coordinates)")
    .def(nb::init<std::string, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle>(),
         nb::arg("name"), nb::arg("index"), nb::arg("q_d"), nb::arg("qd_d"), nb::arg("qdd_d"),
         nb::arg("gains"), nb::arg("error"));
  nb::class_<WristSensorSpec>(m, "WristSensorSpec", "a wrist force/torque sensor's processing")
    .def(nb::init<double, double, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle>(),
         nb::arg("weight"), nb::arg("alpha"), nb::arg("tool_com"), nb::arg("bias"), nb::arg("w"),
         nb::arg("raw"), nb::arg("tare_sum"), nb::arg("counts"));
  nb::class_<HybridSpec, TaskSpec>(m, "HybridSpec", "a hybrid motion/force task",
                                   nb::type_slots(hybrid_slots))
    .def(nb::init<std::string, int, int, std::string, std::string, nb::handle, nb::handle,
                  nb::handle, double, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle, int, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle>(),
         nb::arg("name"), nb::arg("frame"), nb::arg("sensor_frame"), nb::arg("force_key"),
         nb::arg("torque_key"), nb::arg("targets"), nb::arg("R_d"), nb::arg("gains"),
         nb::arg("dt"), nb::arg("T6"), nb::arg("Omega"), nb::arg("sigma"), nb::arg("F_d"),
         nb::arg("integral"), nb::arg("sensor"), nb::arg("sense"), nb::arg("step").none(),
         nb::arg("normal").none(), nb::arg("normal_axis"), nb::arg("error"), nb::arg("x"),
         nb::arg("R"), nb::arg("twist"), nb::arg("p_s"), nb::arg("R_s"), nb::arg("wrench"),
         nb::arg("force_command"), nb::arg("life").none(), nb::arg("cycle_force"));
  // ObjectTask (cooperation/grasp.py)
  nb::class_<ObjectSpec, TaskSpec>(m, "ObjectSpec", "a robot's task at the load it holds")
    .def(nb::init<std::string, int, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, double, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle>(),
         nb::arg("name"), nb::arg("frame"), nb::arg("grasp_p"), nb::arg("grasp_R"),
         nb::arg("x_d"), nb::arg("R_d"), nb::arg("v_d"), nb::arg("a_d"), nb::arg("gains"),
         nb::arg("commanding"), nb::arg("command"), nb::arg("error"), nb::arg("F_star"),
         nb::arg("x"), nb::arg("R"), nb::arg("twist"), nb::arg("p_flange"), nb::arg("R_flange"),
         nb::arg("Lambda"), nb::arg("force"), nb::arg("wrench"), nb::arg("rows").none(),
         nb::arg("mass"), nb::arg("inertia").none(), nb::arg("p_L").none(),
         nb::arg("gain").none(), nb::arg("tensions").none(), nb::arg("moments").none(),
         nb::arg("b").none(), nb::arg("W").none());
  nb::class_<NominalSpec, BehaviourSpec>(m, "NominalSpec", "a nominal-posture potential")
    .def(nb::init<nb::handle, nb::handle>(), nb::arg("q_nominal"), nb::arg("stiffness"));
  nb::class_<LimitsSpec, BehaviourSpec>(m, "LimitsSpec", "a joint-limit potential")
    .def(nb::init<nb::handle, nb::handle, nb::handle, nb::handle, nb::handle>(), nb::arg("iq"),
         nb::arg("iv"), nb::arg("upper_on"), nb::arg("lower_on"), nb::arg("stiffness"));
  nb::class_<CoordinationSpec, BehaviourSpec>(m, "CoordinationSpec",
                                              "a base/arm coordination potential")
    .def(nb::init<int, int, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle>(),
         nb::arg("base_frame"), nb::arg("effector_frame"), nb::arg("u"), nb::arg("r_nominal"),
         nb::arg("h_nominal"), nb::arg("K"), nb::arg("arm"));
  nb::class_<SelfCollisionSpec, BehaviourSpec>(m, "SelfCollisionSpec",
                                               "a capsule self-collision potential")
    .def(nb::init<std::string, nb::handle, nb::handle, nb::handle, nb::handle, nb::handle,
                  nb::handle, nb::handle, nb::handle, nb::handle>(),
         nb::arg("name"), nb::arg("frames"), nb::arg("a_local"), nb::arg("b_local"), nb::arg("i"),
         nb::arg("j"), nb::arg("radius_sum"), nb::arg("bound_sum"), nb::arg("d0"),
         nb::arg("stiffness"));
  nb::class_<UprightSpec, BehaviourSpec>(m, "UprightSpec", "an upright-axis potential")
    .def(nb::init<int, int, nb::handle, nb::handle>(), nb::arg("frame"), nb::arg("axis"),
         nb::arg("up"), nb::arg("K"));
  nb::class_<GazeSpec, BehaviourSpec>(m, "GazeSpec", "a gaze potential")
    .def(nb::init<std::string, int, int, nb::handle, nb::handle>(), nb::arg("name"),
         nb::arg("frame"), nb::arg("axis"), nb::arg("target"), nb::arg("K"));
  nb::class_<PostureSpec>(m, "PostureSpec", "the posture task: its behaviours' potentials",
                          nb::type_slots(posture_slots))
    .def(nb::init<std::string, nb::handle, nb::handle, nb::handle, nb::sequence>(),
         nb::arg("name"), nb::arg("kv"), nb::arg("gradient"), nb::arg("torque"),
         nb::arg("behaviours"))
    .def_ro("behaviours", &PostureSpec::behaviours);
  nb::class_<TaskLevel>(m, "TaskLevel", "one operational-space priority level",
                        nb::type_slots(level_slots))
    .def(nb::init<nb::sequence, nb::handle>(), nb::arg("parts"), nb::arg("hook").none());
  nb::class_<Plan>(m, "Plan", "a controller's task hierarchy (opspace.control)",
                   nb::type_slots(plan_slots))
    .def(nb::init<const KernelModel &, nb::sequence, nb::sequence, nb::handle>(),
         nb::arg("model"), nb::arg("levels"), nb::arg("watch"), nb::arg("config_error"));


  nb::class_<Kernel>(m, "Kernel", "per-state quantities of a Model (one per RobotData)")
    .def(nb::init<const KernelModel &>(), nb::arg("model"), nb::keep_alive<1, 2>())
    .def_prop_ro("nq", &Kernel::nq)
    .def_prop_ro("nv", &Kernel::nv)
    .def("update", &Kernel::update, nb::arg("q"), nb::arg("v"))
    .def_prop_ro("M", &Kernel::M)
    .def_prop_ro("Minv", &Kernel::Minv)
    .def_prop_ro("nle", &Kernel::nle)
    .def_prop_ro("g", &Kernel::g)
    .def_prop_ro("q", &Kernel::q_view)
    .def_prop_ro("v", &Kernel::v_view)
    .def("frame_jacobian", &Kernel::frame_jacobian, nb::arg("fid"))
    .def("frame_pose", &Kernel::frame_pose, nb::arg("fid"))
    .def("frame_Jdot_v", &Kernel::frame_Jdot_v, nb::arg("fid"))
    .def("operational_space", &Kernel::operational_space, nb::arg("fid"), nb::arg("rows"),
         nb::arg("rcond"))
    .def("task_space", &Kernel::task_space, nb::arg("J"), nb::arg("Jdot_v"), nb::arg("rcond"))
    .def("cycle", &Kernel::cycle, nb::arg("plan"), nb::arg("sensors").none(), nb::arg("rcond"),
         nb::arg("tau_limit"), nb::arg("projected"))
    .def("capsule_distances", &Kernel::capsule_distances, nb::arg("spec"));

  bind_reflexes(m); // the reflexes' block (above)
  bind_observer(m); // the disturbance observer's block (above)
}
