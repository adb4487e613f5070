// masterhelper._cascade.plan_arm: one arm's joint reference along the object's path.
//
// The specification is masterhelper/motion/planning.py (plan, compiled=False)
// and masterhelper/motion/ik.py (solve_ik): this file computes the same numbers,
// to round-off, in one call per arm instead of Python calls per sample and per
// iteration. Damped Newton (Levenberg-Marquardt) on SE(3) per sample,
// warm-started from the previous sample (a non-redundant arm from the previous
// sample's second-order extrapolation: the same solution to the IK tolerance in
// fewer iterations); then the joint rates and accelerations through the
// pseudo-inverse of the task rows of the LOCAL tool Jacobian, taken at the
// converged iteration. Kinematics and spatial algebra come from Pinocchio:
// computeJointJacobians(q) (forwardKinematics' placements and the joint
// Jacobians in one pass) + updateFramePlacement + getFrameJacobian (the numbers
// of framesForwardKinematics and computeFrameJacobian, which the Python calls),
// log6, Jlog6, SE3 actions, integrate, difference, forwardKinematics +
// getFrameAcceleration for the drift J̇ q̇.

// Pinocchio first: it sets the Boost.MPL limits that boost::python then uses.
#include <pinocchio/fwd.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/spatial.hpp>

#include <boost/python/extract.hpp>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "kernel.hpp"
#include <nanobind/stl/tuple.h>

#include <Eigen/Dense>
#include <Eigen/SVD>

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

namespace nb = nanobind;

namespace {

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using SE3 = pinocchio::SE3;
using Motion = pinocchio::Motion;
using VectorXd = Eigen::VectorXd;
using MatrixXd = Eigen::MatrixXd;
using Vector6 = Eigen::Matrix<double, 6, 1>;
using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Matrix3R = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
using Matrix4R = Eigen::Matrix<double, 4, 4, Eigen::RowMajor>;

using mh::InIndex;  // the boundary's array types: kernel.hpp's, and two of its own
using mh::InMatrix;
using mh::InVec;
using InCube = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using OutMatrix = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

//: numpy.linalg.pinv's default cut-off, relative to the largest singular value.
constexpr double kPinvRcond = 1e-15;
//: plan_arm's statuses: every sample solved, IK without convergence, a branch jump.
enum Status { kSolved = 0, kNoConvergence = 1, kJump = 2 };

const Model &extract_model(nb::handle h) {
  boost::python::extract<const Model &> ex(h.ptr());
  if (!ex.check())
    throw nb::type_error(
        "model: expected a pinocchio.Model (is `import pinocchio` done, and is masterhelper "
        "built against this pin version?)");
  return ex();
}

// The settings of ik.solve_ik and planning.plan.
struct Settings {
  double tol, damping, max_step, max_joint_step, posture_gain, max_condition;
  int max_iter;
};

// Task-space matrices of a non-redundant arm (d = nv <= 6): no heap.
using SmallMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>;

class ArmPlanner {
 public:
  ArmPlanner(const Model &model, pinocchio::FrameIndex frame, std::vector<Eigen::Index> rows,
             const Settings &s)
      : model_(model), data_(model), frame_(frame), rows_(std::move(rows)), s_(s),
        nq_(model.nq), nv_(model.nv), d_(static_cast<Eigen::Index>(rows_.size())),
        J_(6, nv_), full_(6, nv_), Je_(d_, nv_), A_(d_, d_), lu_(d_), e_(d_), task_(d_),
        q_next_(nq_), step_(nv_), diff_(nv_), zero_(VectorXd::Zero(nv_)) {}

  bool redundant() const { return nv_ > d_; }

  // ik.solve_ik: damped Newton from q (overwritten by the solution). Returns
  // whether it converged; *residual is the last task-row error norm. On return
  // the kinematics (and J_) are those of q: rates() continues from them.
  bool solve(const SE3 &target, VectorXd &q, const VectorXd &posture, const VectorXd &lower,
             const VectorXd &upper, double *residual) {
    double err_norm = INFINITY;
    Matrix6 Jlog;
    for (int it = 0; it < s_.max_iter; ++it) {
      kinematics(q);
      const SE3 tool_M_target = data_.oMf[frame_].actInv(target);
      const Vector6 err = pinocchio::log6(tool_M_target).toVector();
      for (Eigen::Index r = 0; r < d_; ++r) e_(r) = err(rows_[r]);
      err_norm = e_.norm();
      if (err_norm < s_.tol) {
        *residual = err_norm;
        return true;
      }
      // d log6(T^-1 T_d) / dq = -Jlog6(T_d^-1 T) J
      pinocchio::Jlog6(tool_M_target.inverse(), Jlog);
      full_.noalias() = Jlog * J_;
      for (Eigen::Index r = 0; r < d_; ++r) Je_.row(r) = full_.row(rows_[r]);
      A_.noalias() = Je_ * Je_.transpose();
      A_.diagonal().array() += s_.damping;
      lu_.compute(A_);
      task_ = lu_.solve(e_);
      step_.noalias() = Je_.transpose() * task_;
      if (redundant()) {  // drift the spare freedom toward the posture (null space of Je)
        pinocchio::difference(model_, q, posture, diff_);
        step_ += null_space(Eigen::JacobiSVD<MatrixXd>(Je_, Eigen::ComputeThinU |
                                                                 Eigen::ComputeThinV),
                            Je_) * (0.5 * diff_);
      }
      const double norm = step_.norm();
      if (norm > s_.max_step) step_ *= s_.max_step / norm;
      pinocchio::integrate(model_, q, step_, q_next_);
      q = q_next_.cwiseMax(lower).cwiseMin(upper);
    }
    *residual = err_norm;
    return false;
  }

  // planning.plan's rates at q, right after solve() converged there (its
  // kinematics and tool Jacobian are reused): v from the tool twist, a from its
  // acceleration (J̇ q̇ removed), plus the null-space posture terms of a redundant
  // arm; returns the null-space rate (zero for a non-redundant arm).
  void rates(const VectorXd &q, const VectorXd &seed, const Vector6 &nu_tool,
             const Vector6 &a_tool, VectorXd &v, VectorXd &a, VectorXd &null_rate) {
    for (Eigen::Index r = 0; r < d_; ++r) Je_.row(r) = J_.row(rows_[r]);
    if (redundant()) {
      redundant_rates(q, seed, nu_tool, a_tool, v, a, null_rate);
      return;
    }
    // planning.joint_rates for both the rates and the accelerations: one LU (and
    // an SVD only where the cheap bound cannot rule out damping).
    const SmallMatrix J = Je_;
    SmallMatrix gram = J * J.transpose();
    Eigen::PartialPivLU<SmallMatrix> lu(gram);
    if (!well_conditioned(gram, lu)) {
      const double lam2 = damping(Eigen::JacobiSVD<SmallMatrix>(J).singularValues());
      gram.diagonal().array() += lam2;
      lu.compute(gram);
    }
    Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 6, 1> task(d_);
    for (Eigen::Index r = 0; r < d_; ++r) task(r) = nu_tool(rows_[r]);
    v = J.transpose() * lu.solve(task);
    null_rate.setZero();
    const Vector6 rhs = a_tool - drift(q, v);
    for (Eigen::Index r = 0; r < d_; ++r) task(r) = rhs(rows_[r]);
    a = J.transpose() * lu.solve(task);
  }

  const Model &model() const { return model_; }

 private:
  // forwardKinematics + updateFramePlacement + the LOCAL tool Jacobian at q in
  // one pass (computeJointJacobians(q) places the joints as forwardKinematics
  // does; getFrameJacobian then gives computeFrameJacobian's numbers).
  void kinematics(const VectorXd &q) {
    pinocchio::computeJointJacobians(model_, data_, q);
    pinocchio::updateFramePlacement(model_, data_, frame_);
    J_.setZero();
    pinocchio::getFrameJacobian(model_, data_, frame_, pinocchio::LOCAL, J_);
  }

  // planning.joint_rates's lambda^2: 0 unless cond(J) > max_condition.
  template <class Values>
  double damping(const Values &s) const {
    const double s0 = s(0), sl = s(s.size() - 1);
    return sl * s_.max_condition > s0 ? 0.0 : std::pow(s0 / s_.max_condition, 2);
  }

  // Whether cond(J) < max_condition for certain, so that joint_rates does not damp
  // (its SVD would give lambda = 0): gram = J J^T and its LU. gram's eigenvalues
  // are positive, so cond(J)^2 = cond(gram) is at most trace^d / det (lambda_max <=
  // trace, det <= lambda_min lambda_max^(d-1); free from the LU, but up to
  // d^d cond(gram)^(d-1)) and at most trace(gram) trace(gram^-1) (up to
  // d^2 cond(gram); one inverse). A margin of 4 covers the round-off. Otherwise
  // (nearer a singularity) the caller takes the SVD.
  bool well_conditioned(const SmallMatrix &gram, const Eigen::PartialPivLU<SmallMatrix> &lu)
      const {
    const double threshold = 0.25 * s_.max_condition * s_.max_condition;
    const double det = lu.determinant(), trace = gram.trace();
    const double by_det = std::pow(trace, static_cast<double>(d_)) / det;
    if (det > 0.0 && std::isfinite(by_det) && by_det < threshold) return true;
    const double by_inverse = trace * lu.inverse().trace();
    return std::isfinite(by_inverse) && by_inverse > 0.0 && by_inverse < threshold;
  }

  // The tool's drift J̇ q̇ (LOCAL, [linear; angular]): its spatial acceleration at q̈ = 0.
  Vector6 drift(const VectorXd &q, const VectorXd &v) {
    pinocchio::forwardKinematics(model_, data_, q, v, zero_);
    return pinocchio::getFrameAcceleration(model_, data_, frame_, pinocchio::LOCAL).toVector();
  }

  // rates() of a redundant arm: the pseudo-inverse rates plus the null-space terms.
  void redundant_rates(const VectorXd &q, const VectorXd &seed, const Vector6 &nu_tool,
                       const Vector6 &a_tool, VectorXd &v, VectorXd &a, VectorXd &null_rate) {
    Eigen::JacobiSVD<MatrixXd> svd(Je_, Eigen::ComputeThinU | Eigen::ComputeThinV);
    const double lam2 = damping(svd.singularValues());
    MatrixXd gram = Je_ * Je_.transpose();
    gram.diagonal().array() += lam2;
    const Eigen::PartialPivLU<MatrixXd> lu(gram);
    for (Eigen::Index r = 0; r < d_; ++r) task_(r) = nu_tool(rows_[r]);
    v = Je_.transpose() * lu.solve(task_);
    const MatrixXd N = null_space(svd, Je_);
    pinocchio::difference(model_, seed, q, diff_);
    null_rate = N * (-s_.posture_gain * diff_);
    v += null_rate;
    const Vector6 rhs = a_tool - drift(q, v);
    for (Eigen::Index r = 0; r < d_; ++r) task_(r) = rhs(rows_[r]);
    a = Je_.transpose() * lu.solve(task_);
    a += N * (-s_.posture_gain * v);
  }

  // I - pinv(J) J, pinv as numpy.linalg.pinv (singular values above 1e-15 x the largest).
  // svd: J's, with thin U and V.
  MatrixXd null_space(const Eigen::JacobiSVD<MatrixXd> &svd, const MatrixXd &J) const {
    const VectorXd &s = svd.singularValues();
    const double cutoff = kPinvRcond * s(0);
    VectorXd inv = VectorXd::Zero(s.size());
    for (Eigen::Index i = 0; i < s.size(); ++i)
      if (s(i) > cutoff) inv(i) = 1.0 / s(i);
    const MatrixXd pinv = svd.matrixV() * inv.asDiagonal() * svd.matrixU().transpose();
    return MatrixXd::Identity(nv_, nv_) - pinv * J;
  }

  const Model &model_;
  Data data_;
  pinocchio::FrameIndex frame_;
  std::vector<Eigen::Index> rows_;
  Settings s_;
  Eigen::Index nq_, nv_, d_;
  Data::Matrix6x J_, full_;
  MatrixXd Je_, A_;
  Eigen::PartialPivLU<MatrixXd> lu_;
  VectorXd e_, task_, q_next_, step_, diff_, zero_;
};

void check_rows(const char *what, size_t got, size_t want) {
  if (got != want)
    throw std::invalid_argument(std::string(what) + ": expected " + std::to_string(want) +
                                " rows, got " + std::to_string(got));
}

void check_cols(const char *what, size_t got, size_t want) {
  if (got != want)
    throw std::invalid_argument(std::string(what) + ": expected " + std::to_string(want) +
                                " columns, got " + std::to_string(got));
}

// planning.plan for one arm: IK at every sample (warm-started), the branch-jump
// check, the rates. Writes q_out (N, nq), v_out, a_out (N, nv) up to the sample
// that failed. Returns (status, sample, value): value is the IK residual
// (kNoConvergence) or the largest joint jump [rad] (kJump).
std::tuple<int, int64_t, double> plan_arm(
    nb::handle model_h, int64_t tool_frame, InIndex rows_in, InMatrix grasp_h,
    InCube rotations, InMatrix translations, InMatrix twists, InMatrix accelerations,
    InVec times, InVec seed_in, InVec lower_in, InVec upper_in, double tol, int max_iter,
    double damping, double max_step, double max_joint_step, double posture_gain,
    double max_condition, OutMatrix q_out, OutMatrix v_out, OutMatrix a_out) {
  const Model &model = extract_model(model_h);
  const size_t nq = model.nq, nv = model.nv, n = times.shape(0);
  if (tool_frame < 0 || tool_frame >= static_cast<int64_t>(model.nframes))
    throw std::invalid_argument("tool_frame: no such frame");
  std::vector<Eigen::Index> rows;
  for (size_t r = 0; r < rows_in.shape(0); ++r) {
    if (rows_in(r) < 0 || rows_in(r) > 5) throw std::invalid_argument("rows: expected 0..5");
    rows.push_back(static_cast<Eigen::Index>(rows_in(r)));
  }
  if (rows.empty() || rows.size() > nv)
    throw std::invalid_argument("rows: between 1 and nv task rows expected");
  check_rows("grasp", grasp_h.shape(0), 4);
  check_cols("grasp", grasp_h.shape(1), 4);
  check_rows("rotations", rotations.shape(0), n);
  if (rotations.shape(1) != 3 || rotations.shape(2) != 3)
    throw std::invalid_argument("rotations: expected shape (N, 3, 3)");
  check_rows("translations", translations.shape(0), n);
  check_cols("translations", translations.shape(1), 3);
  check_rows("twists", twists.shape(0), n);
  check_cols("twists", twists.shape(1), 6);
  check_rows("accelerations", accelerations.shape(0), n);
  check_cols("accelerations", accelerations.shape(1), 6);
  if (seed_in.shape(0) != nq || lower_in.shape(0) != nq || upper_in.shape(0) != nq)
    throw std::invalid_argument("seed, lower, upper: expected " + std::to_string(nq) +
                                " values");
  check_rows("q_out", q_out.shape(0), n);
  check_cols("q_out", q_out.shape(1), nq);
  check_rows("v_out", v_out.shape(0), n);
  check_cols("v_out", v_out.shape(1), nv);
  check_rows("a_out", a_out.shape(0), n);
  check_cols("a_out", a_out.shape(1), nv);
  if (max_iter < 1) throw std::invalid_argument("max_iter: at least one iteration");

  const Settings settings{tol, damping, max_step, max_joint_step, posture_gain, max_condition,
                          max_iter};
  ArmPlanner planner(model, static_cast<pinocchio::FrameIndex>(tool_frame), rows, settings);
  const Matrix4R H = Eigen::Map<const Matrix4R>(grasp_h.data());
  const SE3 grasp(H.topLeftCorner<3, 3>(), H.topRightCorner<3, 1>());
  const VectorXd seed = Eigen::Map<const VectorXd>(seed_in.data(), nq);
  const VectorXd lower = Eigen::Map<const VectorXd>(lower_in.data(), nq);
  const VectorXd upper = Eigen::Map<const VectorXd>(upper_in.data(), nq);

  VectorXd q_prev = seed, guess(nq), q(nq), v(nv), a(nv), null_rate = VectorXd::Zero(nv);
  VectorXd jump_step(nv), null_step(nv), extrapolation(nv);
  // Only C++ below (the arrays and the model stay alive in the caller): other
  // Python threads, e.g. planning the team's other arms, run meanwhile.
  nb::gil_scoped_release unlocked;
  for (size_t k = 0; k < n; ++k) {
    const double t = times(k);
    guess = q_prev;
    if (k && planner.redundant()) {
      null_step = (t - times(k - 1)) * null_rate;
      pinocchio::integrate(model, q_prev, null_step, guess);
    }
    const SE3 target = SE3(Eigen::Map<const Matrix3R>(rotations.data() + 9 * k),
                           Eigen::Map<const Eigen::Vector3d>(translations.data() + 3 * k)) *
                       grasp;
    double residual = 0.0;
    bool solved = false;
    if (k && !planner.redundant()) {
      // A non-redundant arm's solution near q_prev is unique: start from the
      // second-order extrapolation q_prev + h v + h^2/2 a, one Newton step from it
      // at the run's spacing where q_prev takes two or three. The solution is the
      // same to the IK tolerance; from q_prev again if it does not converge.
      const double h = t - times(k - 1);
      extrapolation = h * v + (0.5 * h * h) * a;
      pinocchio::integrate(model, q_prev, extrapolation, q);
      solved = planner.solve(target, q, seed, lower, upper, &residual);
    }
    if (!solved) {
      q = guess;
      if (!planner.solve(target, q, seed, lower, upper, &residual))
        return {kNoConvergence, static_cast<int64_t>(k), residual};
    }
    if (k) {
      pinocchio::difference(model, q_prev, q, jump_step);
      const double jump = jump_step.cwiseAbs().maxCoeff();
      if (jump > max_joint_step) return {kJump, static_cast<int64_t>(k), jump};
    }
    const Vector6 twist = Eigen::Map<const Vector6>(twists.data() + 6 * k);
    const Vector6 acc = Eigen::Map<const Vector6>(accelerations.data() + 6 * k);
    const Vector6 nu_tool = grasp.actInv(Motion(twist)).toVector();
    const Vector6 a_tool = grasp.actInv(Motion(acc)).toVector();
    planner.rates(q, seed, nu_tool, a_tool, v, a, null_rate);
    Eigen::Map<VectorXd>(q_out.data() + nq * k, nq) = q;
    Eigen::Map<VectorXd>(v_out.data() + nv * k, nv) = v;
    Eigen::Map<VectorXd>(a_out.data() + nv * k, nv) = a;
    q_prev = q;
  }
  return {kSolved, static_cast<int64_t>(n), 0.0};
}

}  // namespace

void register_ik(nb::module_ &m) {
  m.attr("PLAN_SOLVED") = int(kSolved);
  m.attr("PLAN_NO_CONVERGENCE") = int(kNoConvergence);
  m.attr("PLAN_JUMP") = int(kJump);
  m.def("plan_arm", &plan_arm, nb::arg("model"), nb::arg("tool_frame"), nb::arg("rows"),
        nb::arg("grasp"), nb::arg("rotations"), nb::arg("translations"), nb::arg("twists"),
        nb::arg("accelerations"), nb::arg("times"), nb::arg("seed"), nb::arg("lower"),
        nb::arg("upper"), nb::arg("tol"), nb::arg("max_iter"), nb::arg("damping"),
        nb::arg("max_step"), nb::arg("max_joint_step"), nb::arg("posture_gain"),
        nb::arg("max_condition"), nb::arg("q_out").noconvert(), nb::arg("v_out").noconvert(),
        nb::arg("a_out").noconvert(),
        "One arm's joint reference along the object's path (masterhelper.motion.planning."
        "plan, compiled=False, is the specification). Returns (status, sample, value): "
        "PLAN_SOLVED, or PLAN_NO_CONVERGENCE with the IK residual, or PLAN_JUMP with the "
        "largest joint jump [rad], at that sample.");
}
