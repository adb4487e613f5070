// masterhelper._cascade: the master-helper cascade (Gao & Cheng 1991, Section 5)
// in one compiled call per control step, and the Pinocchio closed chain's
// sub-step loop in one call per control period.
//
// The specification is masterhelper/control/cascade.py
// (MasterHelperController.allocate, with the squeeze of Squeezing.apply_squeeze in
// control/squeeze.py); src/README.md maps every function here to its Python
// counterpart. This file computes the same numbers, to round-off, on the same
// pin.Model objects (taken from Python through the pin wheel's own boost::python
// converters); masterhelper/control/compiled.py is its Python side. All dynamics
// and spatial algebra come from Pinocchio: rnea, difference, integrate,
// constraintDynamics, Jacobian time variation, SE3 actions on joint motion subspaces.
//
// Built against the pin wheel's libpinocchio (exact same version as `pin` at run
// time), without -march=native, with nanobind's NOMINSIZE.

#include "kernel.hpp"

#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/proximal.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/visitor.hpp>

#include <nanobind/eigen/dense.h>
#include <nanobind/stl/vector.h>

#include <Eigen/SVD>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace mh {
namespace {

using Matrix6x = Data::Matrix6x;
// Task-space matrices: at most 6 x 6 (planar 3, spatial 6), no heap.
using SmallMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>;
using BoolVec = Eigen::Matrix<bool, Eigen::Dynamic, 1>;
// The spatial square case (6 task rows, 6 joints: a UR5's), fixed-size views of
// the arm's dynamic-size buffers, so that Eigen unrolls its products.
using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;
using Map6 = Eigen::Map<const Matrix6>;
using MapV6 = Eigen::Map<Vector6>;
using MapCV6 = Eigen::Map<const Vector6>;

//: Condition numbers up to this one are taken from the eigenvalues of the
//: Jacobian's Gram matrix (relative round-off ~ eps cond^2 <= 2e-12); larger
//: ones from a singular value decomposition, as in the reference. Non-square
//: hand-ons (an SVD least squares, as the reference's) are compiled up to it.
constexpr double kGramCondition = 1e2;
//: Square Jacobians with cond <= this (and <= max_condition) pass deficits on by
//: an LU solve of J^T f = deficit (relative round-off ~ eps cond <= 2e-12);
//: other hand-ons are left to the reference (see Cascade::transmit).
constexpr double kLuCondition = 1e4;
enum Status { kDone = 0, kProjection = 1, kIllConditioned = 2, kSqueeze = 3 };
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// One column block of the LOCAL frame Jacobian from the joint placements that
// rnea has just computed (data.liMi, the joints' motion subspaces): the
// arithmetic of Pinocchio's computeFrameJacobian(LOCAL) backward pass, without
// its second forward kinematics.
struct LocalJacobianStep : pinocchio::fusion::JointUnaryVisitorBase<LocalJacobianStep> {
  typedef boost::fusion::vector<const Model &, Data &, Matrix6x &> ArgsType;

  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel> &jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived> &jdata,
                   const Model &model, Data &data, Matrix6x &J) {
    const auto i = jmodel.id();
    const auto parent = model.parents[i];
    data.iMf[parent] = data.liMi[i] * data.iMf[i];
    jmodel.jointCols(J) = data.iMf[i].actInv(jdata.S());
  }
};

// The inverse of a 6 x 6 matrix from its LU factors, one column at a time: each
// column is a fixed-size vector solve, which Eigen unrolls completely (its
// inverse() takes the blocked matrix-solve path, several times dearer at 6 x 6).
template <typename LU>
void inverse_by_columns(const LU &lu, Matrix6 &inv) {
  for (int c = 0; c < 6; ++c) inv.col(c) = lu.solve(Vector6::Unit(c));
}

struct ArmKernel {
  Model model;
  Data data, rate_data;
  ArmSpec spec;
  pinocchio::FrameIndex frame_id = 0;
  pinocchio::JointIndex joint_id = 0;
  bool mimic = false, identity_map = true;
  bool six = false;  // nv == dim == 6: the fixed-size products
  int nq = 0, nv = 0, q_off = 0, v_off = 0, j_off = 0;
  VectorXd limit_qp;  // the projector's limits: inf -> 1e20

  // Per step: feedback, own torque, Jacobians.
  VectorXd q, v, dq, a, own;
  Matrix6x J6, dJ6;
  MatrixXd J, J_held;  // task rows (dim, nv); J_held: predicted over the squeeze's hold
  SmallMatrix chain;   // spec.chain, (dim, dim) (0 x 0 for the last arm)
  // Per pass: the cascade's outputs for this arm.
  VectorXd help, required, limited_required, clipped, tau, deficit, untransmitted, tmp, extra;
  BoolVec saturated;
  VectorXd f, handed;  // (dim,)
  double cond = kNaN;
  // The plain pass, kept for the squeeze.
  VectorXd required_plain, tau_plain;
  BoolVec saturated_plain;
  // Hand-on.
  SmallMatrix gram;
  Eigen::SelfAdjointEigenSolver<SmallMatrix> eig;
  Eigen::PartialPivLU<SmallMatrix> lu;
  SmallMatrix inverse;
  // The spatial square case (6 x 6, a UR5's), fixed-size: the common hand-on.
  Eigen::PartialPivLU<Matrix6> lu6;
  Matrix6 inverse6;
  Vector6 f6;
  // The last certified Jacobian (see Cascade::certified): J_ref and a lower bound
  // on its smallest singular value, 1 / |J_ref^-1|_F (0: none yet).
  Matrix6 J_ref;
  double sigma_ref = 0.0;
  Projector projector{1, 1};
  ProjectionResult projection;
};

struct Outputs {
  double *tau = nullptr, *required = nullptr, *zero_payload = nullptr, *help = nullptr,
         *deficit = nullptr, *wrench_missing = nullptr, *handed_on = nullptr,
         *untransmitted = nullptr, *condition = nullptr, *jacobian = nullptr,
         *squeeze = nullptr;
  bool *saturated = nullptr;
};

class Cascade {
 public:
  Cascade(const Cascade &) = delete;
  Cascade &operator=(const Cascade &) = delete;
  Cascade(const std::vector<ArmSpec> &specs, InIndex rows, double max_condition,
          bool master_only)
      : max_condition_(max_condition), master_only_(master_only) {
    const size_t m = specs.size();
    if (m == 0) throw std::invalid_argument("arms: a team needs at least one arm");
    for (size_t k = 0; k < rows.shape(0); ++k) {
      const int64_t r = rows(k);
      if (r < 0 || r > 5) throw std::invalid_argument("rows: task rows must be in 0..5");
      rows_.push_back(static_cast<int>(r));
    }
    dim_ = static_cast<int>(rows_.size());
    if (dim_ < 1 || dim_ > 6) throw std::invalid_argument("rows: 1 to 6 task rows expected");
    all_rows_ = dim_ == 6;
    for (int r = 0; r < dim_; ++r) all_rows_ = all_rows_ && rows_[r] == r;

    arms_.resize(m);
    int q_off = 0, v_off = 0, j_off = 0;
    for (size_t i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      const std::string who = "arms[" + std::to_string(i) + "]";
      arm.spec = specs[i];
      arm.model = extract_ref<Model>(specs[i].model, (who + ".model").c_str());
      arm.data = Data(arm.model);
      arm.rate_data = Data(arm.model);
      arm.nq = arm.model.nq;
      arm.nv = arm.model.nv;
      arm.q_off = q_off;
      arm.v_off = v_off;
      arm.j_off = j_off;
      q_off += arm.nq;
      v_off += arm.nv;
      j_off += dim_ * arm.nv;
      const int64_t fid = specs[i].tool_frame;
      if (fid < 0 || fid >= static_cast<int64_t>(arm.model.nframes))
        throw std::invalid_argument(who + ".tool_frame: frame id " + std::to_string(fid) +
                                    " out of range");
      arm.frame_id = static_cast<pinocchio::FrameIndex>(fid);
      arm.joint_id = arm.model.frames[arm.frame_id].parentJoint;
      arm.mimic = arm.model.mimic_joint_supports[arm.joint_id].size() > 1;
      const int n = arm.nv;
      const ArmSpec &s = arm.spec;
      if (s.limit.size() != n)
        throw std::invalid_argument(who + ".limit: needs " + std::to_string(n) + " values");
      for (const MatrixXd *L : {&s.limit_map, &s.limit_map_inv})
        if (L->rows() != n || L->cols() != n)
          throw std::invalid_argument(who + ".limit_map(_inv): needs shape (" +
                                      std::to_string(n) + ", " + std::to_string(n) + ")");
      const bool last = i + 1 == m;
      if (!last && (s.chain.rows() != dim_ || s.chain.cols() != dim_))
        throw std::invalid_argument(who + ".chain: needs shape (" + std::to_string(dim_) + ", " +
                                    std::to_string(dim_) + ")");
      if (last && s.chain.size() != 0)
        throw std::invalid_argument(who + ".chain: the last arm hands nothing on (empty)");
      arm.identity_map = s.limit_map.isIdentity(0.0) && s.limit_map_inv.isIdentity(0.0);
      arm.chain = s.chain;
      arm.six = n == 6 && dim_ == 6;
      arm.limit_qp = s.limit.unaryExpr([](double x) { return std::isfinite(x) ? x : 1e20; });
      for (VectorXd *x : {&arm.v, &arm.dq, &arm.a, &arm.own, &arm.help, &arm.required,
                          &arm.limited_required, &arm.clipped, &arm.tau, &arm.deficit,
                          &arm.untransmitted, &arm.tmp, &arm.extra, &arm.required_plain,
                          &arm.tau_plain})
        x->setZero(n);
      arm.saturated.setZero(n);
      arm.saturated_plain.setZero(n);
      arm.q.setZero(arm.nq);
      arm.J6.setZero(6, n);
      arm.dJ6.setZero(6, n);
      arm.J.setZero(dim_, n);
      arm.J_held.setZero(dim_, n);
      arm.f.setZero(dim_);
      arm.handed.setZero(dim_);
      const int k = std::min(dim_, n);
      arm.gram.setZero(k, k);
      arm.eig = Eigen::SelfAdjointEigenSolver<SmallMatrix>(k);
      arm.lu = Eigen::PartialPivLU<SmallMatrix>(dim_);
      if (s.projected) arm.projector = Projector(n, dim_);
    }
    nq_ = q_off;
    nv_ = v_off;
    nj_ = j_off;
  }

  int nq() const { return nq_; }
  int nv() const { return nv_; }
  int m() const { return static_cast<int>(arms_.size()); }
  int dim() const { return dim_; }
  int jacobian_size() const { return nj_; }
  int members() const { return static_cast<int>(T_.rows()); }
  bool squeezing() const { return squeeze_; }

  void set_outputs(OutVec tau, OutVec required, OutVec zero_payload, OutVec help, OutVec deficit,
                   OutBool saturated, OutVec wrench_missing, OutVec handed_on,
                   OutVec untransmitted, OutVec condition, OutVec jacobian, OutVec squeeze) {
    auto check = [](size_t got, size_t want, const char *name) {
      if (got != want)
        throw std::invalid_argument(std::string(name) + ": expected " + std::to_string(want) +
                                    " values, got " + std::to_string(got));
    };
    const size_t nv = nv_, md = arms_.size() * dim_;
    check(tau.size(), nv, "tau");
    check(required.size(), nv, "required");
    check(zero_payload.size(), nv, "zero_payload");
    check(help.size(), nv, "help");
    check(deficit.size(), nv, "deficit");
    check(saturated.size(), nv, "saturated");
    check(wrench_missing.size(), md, "wrench_missing");
    check(handed_on.size(), md, "handed_on");
    check(untransmitted.size(), nv, "untransmitted");
    check(condition.size(), arms_.size(), "condition");
    check(jacobian.size(), nj_, "jacobian");
    squeeze_size_ = squeeze.size();
    out_ = {tau.data(),           required.data(),  zero_payload.data(), help.data(),
            deficit.data(),       wrench_missing.data(), handed_on.data(), untransmitted.data(),
            condition.data(),     jacobian.data(),  squeeze.data(),      saturated.data()};
    // Keep the arrays alive while their memory is written.
    owners_ = {nb::cast(tau),      nb::cast(required),       nb::cast(zero_payload),
               nb::cast(help),     nb::cast(deficit),        nb::cast(saturated),
               nb::cast(wrench_missing), nb::cast(handed_on), nb::cast(untransmitted),
               nb::cast(condition), nb::cast(jacobian),      nb::cast(squeeze)};
    bound_ = true;
  }

  // The commanded squeeze (Squeezing.set_squeeze): target, the tensions every
  // step makes the model's (n_members,); P, the pure member forces of a unit
  // tension of each member (n_members, m dim), row k raveled (m, dim); E, the free
  // null-space directions (n_free, m dim), row k = E[k] raveled; T, the tension
  // rows of the linkage's D (n_members, m dim); payload, the dynamic parameters
  // of the payload at the master's tool joint (10,) (payload_wrench_at_tool).
  void set_squeeze(const VectorXd &target, const RowMatrixXd &P, const RowMatrixXd &E,
                   const RowMatrixXd &T, const VectorXd &payload, double margin,
                   double accuracy) {
    const int m = static_cast<int>(arms_.size());
    if ((E.rows() && E.cols() != m * dim_) || T.cols() != m * dim_ || P.cols() != m * dim_)
      throw std::invalid_argument("squeeze P, E, T: expected m dim columns");
    if (static_cast<size_t>(T.rows()) != squeeze_size_ ||
        static_cast<size_t>(P.rows()) != squeeze_size_ ||
        static_cast<size_t>(target.size()) != squeeze_size_)
      throw std::invalid_argument("squeeze target, P, T: one per squeeze output expected");
    if (payload.size() != 10)
      throw std::invalid_argument("squeeze payload: 10 dynamic parameters expected");
    target_ = target;
    P_ = P;
    E_ = E;
    T_ = T;
    payload_ = pinocchio::Inertia::FromDynamicParameters(payload);
    F_.setZero(m, dim_);
    margin_ = margin;
    accuracy_ = accuracy;
    squeeze_ = true;
  }
  // Squeezing.retarget_squeeze: the tensions the next steps make the model's.
  void retarget(const VectorXd &target) {
    if (!squeeze_) throw std::runtime_error("retarget: no squeeze commanded");
    if (target.size() != target_.size())
      throw std::invalid_argument("retarget: one tension per member expected");
    target_ = target;
  }
  void clear_squeeze() { squeeze_ = false; }

  // One control step. Returns kDone, or (outputs partly written) the reason the
  // step must be computed by the reference: kIllConditioned when a hand-on is
  // damped or ill-conditioned (see transmit()), kProjection when a redundant
  // arm's projection QP is degenerate, kSqueeze when the squeeze's QP or its
  // realized tension is not reproducible to round-off.
  int step(InVec q, InVec v, InVec q_d, InVec v_d, InVec a_d, bool with_condition, double hold) {
    if (!bound_) throw std::runtime_error("step: call set_outputs first");
    check_sizes(q.shape(0), v.shape(0), a_d.shape(0));
    check_sizes(q_d.shape(0), v_d.shape(0), v_d.shape(0));
    for (ArmKernel &arm : arms_) {
      const int n = arm.nv;
      arm.q = Eigen::Map<const VectorXd>(q.data() + arm.q_off, arm.nq);
      arm.v = Eigen::Map<const VectorXd>(v.data() + arm.v_off, n);
      const auto q_di = Eigen::Map<const VectorXd>(q_d.data() + arm.q_off, arm.nq);
      const auto v_di = Eigen::Map<const VectorXd>(v_d.data() + arm.v_off, n);
      const auto a_di = Eigen::Map<const VectorXd>(a_d.data() + arm.v_off, n);
      // Feedback: a = a_d - kd (v - v_d) - kp (q ⊖ q_d).
      pinocchio::difference(arm.model, q_di, arm.q, arm.dq);
      arm.a = a_di - arm.spec.kd * (arm.v - v_di) - arm.spec.kp * arm.dq;
      arm.own = pinocchio::rnea(arm.model, arm.data, arm.q, arm.v, arm.a);
      tool_jacobian(arm);
    }
    int status = pass(false, with_condition);
    if (status != kDone) return status;
    if (squeeze_) {
      status = squeeze(hold, with_condition);
      if (status != kDone) return status;
    }
    write_outputs();
    return kDone;
  }

 private:
  void check_sizes(size_t nq, size_t nv, size_t na) const {
    if (nq != static_cast<size_t>(nq_) || nv != static_cast<size_t>(nv_) ||
        na != static_cast<size_t>(nv_))
      throw std::invalid_argument("state: expected q of " + std::to_string(nq_) +
                                  " values and v, a of " + std::to_string(nv_));
  }

  void tool_jacobian(ArmKernel &arm) {
    if (arm.mimic) {
      pinocchio::computeFrameJacobian(arm.model, arm.data, arm.q, arm.frame_id,
                                      pinocchio::LOCAL, arm.J6);
    } else {
      arm.data.iMf[arm.joint_id] = arm.model.frames[arm.frame_id].placement;
      for (pinocchio::JointIndex j = arm.joint_id; j > 0; j = arm.model.parents[j])
        LocalJacobianStep::run(arm.model.joints[j], arm.data.joints[j],
                               LocalJacobianStep::ArgsType(arm.model, arm.data, arm.J6));
    }
    if (all_rows_)
      arm.J = arm.J6;
    else
      for (int r = 0; r < dim_; ++r) arm.J.row(r) = arm.J6.row(rows_[r]);
  }

  // MasterHelperController.cascade: every arm's clip (or projection) and hand-on,
  // with the squeeze's extra torques if with_extra.
  int pass(bool with_extra, bool with_condition) {
    const size_t m = arms_.size();
    const ArmKernel *prev = nullptr;
    for (size_t i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      if (prev != nullptr && arm.six)
        MapV6(arm.help.data()).noalias() =
            Map6(arm.J.data()).transpose() * MapCV6(prev->handed.data());
      else if (prev != nullptr)
        arm.help.noalias() = arm.J.transpose().lazyProduct(prev->handed);
      else
        arm.help.setZero();
      arm.required = arm.own + arm.help;
      if (with_extra) arm.required += arm.extra;
      const bool last = master_only_ || i + 1 == m;
      arm.cond = kNaN;
      if (arm.spec.projected && outside(arm)) {
        arm.projector(arm.J, arm.required, arm.spec, arm.projection);
        ProjectionResult &p = arm.projection;
        if (p.kind == ProjectionResult::kRoute) return kProjection;
        if (p.kind == ProjectionResult::kProjected) {
          arm.tau = p.tau;
          arm.deficit = p.deficit;
          arm.saturated = p.saturated;
          arm.f = p.f;
          hand_on(arm);
          arm.untransmitted.setZero();
          if (with_condition) arm.cond = condition_number(arm);
          prev = &arm;
          continue;
        }
      }
      clip(arm);
      if (with_condition) arm.cond = condition_number(arm);
      if (last) {
        arm.f.setZero();
        arm.handed.setZero();
        arm.untransmitted = arm.deficit;
        prev = nullptr;
      } else {
        if (!transmit(arm)) return kIllConditioned;
        hand_on(arm);
        prev = &arm;
      }
    }
    return kDone;
  }

  // handed = chain f (the wrench the next arm is asked for).
  static void hand_on(ArmKernel &arm) {
    if (arm.six && arm.chain.size() == 36)
      MapV6(arm.handed.data()).noalias() = Map6(arm.chain.data()) * MapCV6(arm.f.data());
    else
      arm.handed.noalias() = arm.chain.lazyProduct(arm.f);
  }

  // cond(J) <= limit, certified without a decomposition from the last Jacobian
  // whose bound |J|_F |J^-1|_F was computed: sigma_min(J) >= sigma_min(J_ref) -
  // |J - J_ref|_2 (Weyl) >= 1 / |J_ref^-1|_F - |J - J_ref|_F, and sigma_max(J) <=
  // |J|_F. Along a run J moves little between control steps, so the 6 x 6
  // inverse is recomputed only when J has moved by a good part of sigma_min.
  // The margin covers the bounds' own round-off (~eps cond relative).
  static bool certified(const ArmKernel &arm, const Map6 &J, double limit) {
    if (!(arm.sigma_ref > 0.0)) return false;
    const double gap = arm.sigma_ref - (J - arm.J_ref).norm();
    return gap > 0.0 && J.norm() <= (1.0 - 1e-9) * limit * gap;
  }

  void write_outputs() {
    for (size_t i = 0; i < arms_.size(); ++i) {
      const ArmKernel &arm = arms_[i];
      const int o = arm.v_off, n = arm.nv;
      Eigen::Map<VectorXd>(out_.tau + o, n) = arm.tau;
      Eigen::Map<VectorXd>(out_.required + o, n) = arm.required;
      Eigen::Map<VectorXd>(out_.zero_payload + o, n) = arm.own;
      Eigen::Map<VectorXd>(out_.help + o, n) = arm.help;
      Eigen::Map<VectorXd>(out_.deficit + o, n) = arm.deficit;
      Eigen::Map<VectorXd>(out_.untransmitted + o, n) = arm.untransmitted;
      Eigen::Map<BoolVec>(out_.saturated + o, n) = arm.saturated;
      Eigen::Map<VectorXd>(out_.wrench_missing + i * dim_, dim_) = arm.f;
      Eigen::Map<VectorXd>(out_.handed_on + i * dim_, dim_) = arm.handed;
      Eigen::Map<RowMatrixXd>(out_.jacobian + arm.j_off, dim_, n) = arm.J;
      out_.condition[i] = arm.cond;
    }
  }

  bool outside(ArmKernel &arm) const {
    if (arm.identity_map)
      arm.tmp = arm.required;
    else
      arm.tmp.noalias() = arm.spec.limit_map.lazyProduct(arm.required);
    return (arm.tmp.array().abs() > arm.spec.limit.array()).any();
  }

  // The reference's clip (in the limits' coordinates).
  void clip(ArmKernel &arm) {
    const int n = arm.nv;
    const ArmSpec &s = arm.spec;
    if (!s.limited) {
      arm.tau = arm.required;
      arm.deficit.setZero();
      arm.saturated.setConstant(false);
      return;
    }
    if (arm.identity_map)
      arm.limited_required = arm.required;
    else
      arm.limited_required.noalias() = s.limit_map.lazyProduct(arm.required);
    for (int j = 0; j < n; ++j) {
      const double x = arm.limited_required[j], lim = s.limit[j];
      const double c = std::min(std::max(x, -lim), lim);
      arm.clipped[j] = c;
      arm.saturated[j] = c != x;
    }
    if (arm.identity_map)
      arm.tau = arm.clipped;
    else
      arm.tau.noalias() = s.limit_map_inv.lazyProduct(arm.clipped);
    arm.deficit = arm.required - arm.tau;
  }

  // cond_2 of the task Jacobian: from the Gram matrix's eigenvalues where that is
  // accurate, else from the singular values (the reference's numpy SVD).
  double condition_number(ArmKernel &arm) {
    const int n = arm.nv;
    if (dim_ <= n)
      arm.gram.noalias() = arm.J * arm.J.transpose();
    else
      arm.gram.noalias() = arm.J.transpose() * arm.J;
    arm.eig.compute(arm.gram, Eigen::EigenvaluesOnly);
    if (arm.eig.info() == Eigen::Success) {
      const auto &lam = arm.eig.eigenvalues();  // ascending
      const double lo = lam[0], hi = lam[lam.size() - 1];
      if (lo > 0.0 && hi <= kGramCondition * kGramCondition * lo) return std::sqrt(hi / lo);
    }
    Eigen::JacobiSVD<MatrixXd> svd(arm.J);
    return cond_from(svd.singularValues());
  }

  static double cond_from(const VectorXd &s) {
    const double last = s[s.size() - 1];
    return last > 0.0 ? s[0] / last : std::numeric_limits<double>::infinity();
  }

  // |J|_F |J^-1|_F >= cond_2 (J^-1 from the LU just computed; cheaper than an
  // exact cond); if above the limit, the exact cond decides. arm.cond is NaN if
  // not computed yet, and updated if computed here.
  bool lu_accurate(ArmKernel &arm, const MatrixXd &J, double limit) {
    if (arm.cond <= limit) return true;
    if (!std::isnan(arm.cond)) return false;
    arm.inverse = arm.lu.inverse();
    if (J.norm() * arm.inverse.norm() <= limit) return true;
    arm.cond = condition_number(arm);
    return arm.cond <= limit;
  }

  // The reference's transmit(J, deficit, max_condition), where it is well posed:
  // f with J^T f = deficit, for a square J with cond(J) <= min(1e4, max_condition)
  // by an LU solve, for a non-square one with cond(J) <= min(1e2, max_condition) by
  // the SVD least squares the reference uses (either gives the reference's f to
  // ~eps cond^2 <= 2e-12 relative). Returns false where the reference's result is
  // not reproducible to round-off by another algorithm (a damped or
  // rank-deficient hand-on: its result moves with the SVD's own round-off,
  // ~eps cond^2): the caller hands that step to the reference.
  bool transmit(ArmKernel &arm) {
    const int n = arm.nv;
    if ((arm.deficit.array() == 0.0).all()) {  // nothing to pass on: f = 0 exactly
      arm.f.setZero();
      arm.untransmitted.setZero();
      return true;
    }
    if (n != dim_) {
      const double limit = std::min(kGramCondition, max_condition_);
      if (std::isnan(arm.cond)) arm.cond = condition_number(arm);
      if (!(arm.cond <= limit)) return false;
      Eigen::JacobiSVD<MatrixXd> svd(arm.J, Eigen::ComputeThinU | Eigen::ComputeThinV);
      const VectorXd &s = svd.singularValues();
      arm.f = svd.matrixU() * ((svd.matrixV().transpose() * arm.deficit).array() / s.array())
                                  .matrix();
    } else if (dim_ == 6) {
      const double limit = std::min(kLuCondition, max_condition_);
      const Map6 J(arm.J.data());
      arm.lu6.compute(J.transpose());
      // As lu_accurate, fixed-size, with the bound certified from the last one
      // where it can be.
      if (!(arm.cond <= limit) && (!std::isnan(arm.cond) || !certified(arm, J, limit))) {
        if (!std::isnan(arm.cond)) return false;
        inverse_by_columns(arm.lu6, arm.inverse6);
        const double inverse_norm = arm.inverse6.norm();
        if (J.norm() * inverse_norm <= limit) {
          arm.J_ref = J;
          arm.sigma_ref = 1.0 / inverse_norm;
        } else {
          arm.cond = condition_number(arm);
          if (!(arm.cond <= limit)) return false;
        }
      }
      arm.f6 = arm.lu6.solve(MapCV6(arm.deficit.data()));
      arm.f = arm.f6;
      MapV6(arm.untransmitted.data()) = MapCV6(arm.deficit.data());
      MapV6(arm.untransmitted.data()).noalias() -= J.transpose() * arm.f6;
      return true;
    } else {
      arm.lu.compute(arm.J.transpose());
      if (!lu_accurate(arm, arm.J, std::min(kLuCondition, max_condition_))) return false;
      arm.f = arm.lu.solve(arm.deficit);
    }
    arm.untransmitted = arm.deficit;
    arm.untransmitted.noalias() -= arm.J.transpose().lazyProduct(arm.f);
    return true;
  }

  // ----------------------------------------------------------- the squeeze
  // Squeezing.apply_squeeze around the plain pass just made: the plain pass's own
  // tensions (Squeezing.own_wrenches, the master's payload from
  // payload_wrench_at_tool), the squeeze's wrenches replacing them by the target
  // (Squeezing.squeeze_wrenches), the pass again with J_held^T s_i added, and the
  // model's tension (t_own + Squeezing.realized_squeeze).
  int squeeze(double hold, bool with_condition) {
    const int m = static_cast<int>(arms_.size());
    VectorXd F_own(m * dim_);
    for (int i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      arm.tmp = arm.tau - arm.own;
      auto out = F_own.segment(i * dim_, dim_);
      if (!wrench_of(arm, arm.J, out)) return kSqueeze;
      if (i == 0) {
        const pinocchio::Force f = payload_ * arm.data.a_gf[arm.joint_id] +
                                   payload_.vxiv(arm.data.v[arm.joint_id]);
        const auto at_tool = arm.model.frames[arm.frame_id].placement.actInv(f).toVector();
        for (int r = 0; r < dim_; ++r) out[r] += at_tool[rows_[r]];
      }
    }
    const VectorXd t_own = T_ * F_own;
    const VectorXd delta = target_ - t_own;
    Eigen::Map<VectorXd>(F_.data(), m * dim_) = P_.transpose() * delta;
    for (ArmKernel &arm : arms_) {
      arm.required_plain = arm.required;
      arm.tau_plain = arm.tau;
      arm.saturated_plain = arm.saturated;
      if (hold != 0.0) {  // J + J̇ h/2: the tool Jacobian at the hold's middle
        pinocchio::computeJointJacobiansTimeVariation(arm.model, arm.rate_data, arm.q, arm.v);
        pinocchio::getFrameJacobianTimeVariation(arm.model, arm.rate_data, arm.frame_id,
                                                 pinocchio::LOCAL, arm.dJ6);
        const double h = 0.5 * hold;
        for (int r = 0; r < dim_; ++r) arm.J_held.row(r) = arm.J.row(r) + h * arm.dJ6.row(rows_[r]);
      } else {
        arm.J_held = arm.J;
      }
    }
    RowMatrixXd S = F_;
    if (E_.rows() > 0) {
      const int status = squeeze_wrenches(S);
      if (status != kDone) return status;
    }
    for (int i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      arm.extra.noalias() = arm.J_held.transpose() * S.row(i).transpose();
    }
    int status = pass(true, with_condition);
    if (status != kDone) return status;
    // Added: dF_i = lstsq(J_held_i^T, tau_i - tau_plain_i); tensions t_own + T dF.
    VectorXd dF(m * dim_);
    for (int i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      arm.tmp = arm.tau - arm.tau_plain;
      auto out = dF.segment(i * dim_, dim_);
      if (!wrench_of(arm, arm.J_held, out)) return kSqueeze;
    }
    Eigen::Map<VectorXd>(out_.squeeze, T_.rows()) = t_own + T_ * dF;
    return kDone;
  }

  // lstsq(J^T, arm.tmp) into out, where another algorithm reproduces numpy's to
  // round-off: an LU solve for a square J with |J|_F |J^-1|_F <= kLuCondition, an
  // SVD least squares for a non-square one with cond <= kGramCondition; false
  // otherwise (the step goes to the reference).
  template <typename Out>
  bool wrench_of(ArmKernel &arm, const MatrixXd &J, Out &&out) {
    if (arm.nv == dim_) {
      arm.lu.compute(J.transpose());
      arm.inverse = arm.lu.inverse();
      if (!(J.norm() * arm.inverse.norm() <= kLuCondition)) return false;
      out = arm.lu.solve(arm.tmp);
    } else {
      Eigen::JacobiSVD<MatrixXd> svd(J.transpose(), Eigen::ComputeThinU | Eigen::ComputeThinV);
      if (!(cond_from(svd.singularValues()) <= kGramCondition)) return false;
      out = svd.solve(arm.tmp);
    }
    return true;
  }

  // Squeezing.squeeze_wrenches: S = F, or F + sum_k z_k E_k with the least |z|
  // keeping the squeeze off the plain pass's clipped coordinates and within the
  // others' limits.
  int squeeze_wrenches(RowMatrixXd &S) {
    const int m = static_cast<int>(arms_.size()), n_free = static_cast<int>(E_.rows());
    std::vector<MatrixXd> eq_A, in_A;
    std::vector<VectorXd> eq_b, lo, hi;
    int n_eq = 0, n_in = 0;
    bool fits = true;
    for (int i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      const ArmSpec &s = arm.spec;
      if (!s.limited) continue;
      const int n = arm.nv;
      const MatrixXd A = s.limit_map * arm.J_held.transpose();  // (nv, dim)
      const VectorXd base = s.limit_map * arm.required_plain;
      const VectorXd lim = s.limit * (1.0 - margin_);
      const MatrixXd Ei = E_.middleCols(i * dim_, dim_);           // (n_free, dim)
      const MatrixXd Az = A * Ei.transpose();                       // (nv, n_free)
      const VectorXd AF = A * F_.row(i).transpose();                // (nv,)
      const int n_sat = static_cast<int>(arm.saturated_plain.count());
      if (n_sat > 0) {
        MatrixXd rows(n_sat, n_free);
        VectorXd rhs(n_sat);
        for (int j = 0, k = 0; j < n; ++j)
          if (arm.saturated_plain[j]) {
            rows.row(k) = Az.row(j);
            rhs[k++] = -AF[j];
          }
        eq_A.push_back(rows);
        eq_b.push_back(rhs);
        n_eq += n_sat;
        fits = false;
      }
      if (n_sat < n) {
        MatrixXd rows(n - n_sat, n_free);
        VectorXd l(n - n_sat), u(n - n_sat);
        for (int j = 0, k = 0; j < n; ++j)
          if (!arm.saturated_plain[j]) {
            rows.row(k) = Az.row(j);
            l[k] = -lim[j] - base[j] - AF[j];
            u[k++] = lim[j] - base[j] - AF[j];
          }
        in_A.push_back(rows);
        lo.push_back(l);
        hi.push_back(u);
        n_in += n - n_sat;
        fits = fits && (l.array() <= 0.0).all() && (u.array() >= 0.0).all();
      }
    }
    if (fits) return kDone;
    MatrixXd A(n_eq, n_free), C(n_in, n_free);
    VectorXd b(n_eq), l(n_in), u(n_in);
    for (size_t k = 0, r = 0; k < eq_A.size(); r += eq_A[k].rows(), ++k) {
      A.middleRows(r, eq_A[k].rows()) = eq_A[k];
      b.segment(r, eq_b[k].size()) = eq_b[k];
    }
    for (size_t k = 0, r = 0; k < in_A.size(); r += in_A[k].rows(), ++k) {
      C.middleRows(r, in_A[k].rows()) = in_A[k];
      l.segment(r, lo[k].size()) = lo[k];
      u.segment(r, hi[k].size()) = hi[k];
    }
    VectorXd z;
    const double scale = std::max(1.0, F_.cwiseAbs().maxCoeff());
    if (least_z(A, b, C, l, u, scale, accuracy_, z) != 0) return kSqueeze;
    for (int k = 0; k < n_free; ++k)
      S += z[k] * Eigen::Map<const RowMatrixXd>(E_.row(k).data(), m, dim_);
    return kDone;
  }

  std::vector<ArmKernel> arms_;
  std::vector<int> rows_;
  int dim_ = 6, nq_ = 0, nv_ = 0, nj_ = 0;
  bool all_rows_ = false;  // rows_ = 0..5: J is J6
  double max_condition_;
  bool master_only_;
  bool squeeze_ = false;
  RowMatrixXd F_, P_, E_, T_;
  VectorXd target_;
  pinocchio::Inertia payload_ = pinocchio::Inertia::Zero();
  double margin_ = 0.0, accuracy_ = 0.0;
  size_t squeeze_size_ = 0;
  Outputs out_;
  std::vector<nb::object> owners_;
  bool bound_ = false;
};

}  // namespace

int cascade_step(nb::handle cascade, const InVec &q, const InVec &v, const InVec &q_d,
                 const InVec &v_d, const InVec &a_d, bool with_condition, double hold) {
  return nb::cast<Cascade &>(cascade).step(q, v, q_d, v_d, a_d, with_condition, hold);
}

void register_cascade(nb::module_ &mod) {
  mod.attr("GRAM_CONDITION") = kGramCondition;
  mod.attr("LU_CONDITION") = kLuCondition;
  mod.attr("DONE") = int(kDone);
  mod.attr("PROJECTION") = int(kProjection);
  mod.attr("ILL_CONDITIONED") = int(kIllConditioned);
  mod.attr("SQUEEZE") = int(kSqueeze);

  nb::class_<ArmSpec>(mod, "ArmSpec",
                      "One arm of the cascade (see masterhelper.control.compiled.arm_spec).")
      .def(nb::init<>())
      .def_rw("model", &ArmSpec::model, "pin.Model (the master's with the payload)")
      .def_rw("tool_frame", &ArmSpec::tool_frame, "tool frame id")
      .def_rw("kp", &ArmSpec::kp)
      .def_rw("kd", &ArmSpec::kd)
      .def_rw("limited", &ArmSpec::limited)
      .def_rw("limit", &ArmSpec::limit, "(nv,), inf where unlimited")
      .def_rw("limit_map", &ArmSpec::limit_map)
      .def_rw("limit_map_inv", &ArmSpec::limit_map_inv)
      .def_rw("projected", &ArmSpec::projected)
      .def_rw("chain", &ArmSpec::chain, "(dim, dim) link to the next arm; (0, 0) for the last");

  nb::class_<Cascade>(mod, "Cascade",
                      "The team's cascade, taken once; step() runs one control step.")
      .def(nb::init<const std::vector<ArmSpec> &, InIndex, double, bool>(), nb::arg("arms"),
           nb::arg("rows"), nb::arg("max_condition"), nb::arg("master_only"))
      .def_prop_ro("nq", &Cascade::nq)
      .def_prop_ro("nv", &Cascade::nv)
      .def_prop_ro("m", &Cascade::m)
      .def_prop_ro("dim", &Cascade::dim)
      .def_prop_ro("jacobian_size", &Cascade::jacobian_size)
      .def_prop_ro("squeezing", &Cascade::squeezing)
      .def("set_outputs", &Cascade::set_outputs, nb::arg("tau").noconvert(),
           nb::arg("required").noconvert(), nb::arg("zero_payload").noconvert(),
           nb::arg("help").noconvert(), nb::arg("deficit").noconvert(),
           nb::arg("saturated").noconvert(), nb::arg("wrench_missing").noconvert(),
           nb::arg("handed_on").noconvert(), nb::arg("untransmitted").noconvert(),
           nb::arg("condition").noconvert(), nb::arg("jacobian").noconvert(),
           nb::arg("squeeze").noconvert(),
           "Bind the flat output arrays that step() writes (kept alive by the kernel).")
      .def("set_squeeze", &Cascade::set_squeeze, nb::arg("target"), nb::arg("P"),
           nb::arg("E"), nb::arg("T"), nb::arg("payload"), nb::arg("margin"),
           nb::arg("accuracy"), "Command a squeeze (see Squeezing.set_squeeze).")
      .def("retarget", &Cascade::retarget, nb::arg("target"),
           "The tensions the next steps make the model's (see Squeezing.retarget_squeeze).")
      .def("clear_squeeze", &Cascade::clear_squeeze)
      .def("step", &Cascade::step, nb::arg("q"), nb::arg("v"), nb::arg("q_d"), nb::arg("v_d"),
           nb::arg("a_d"), nb::arg("with_condition") = true, nb::arg("hold") = 0.0,
           "One control step on flat arrays. Returns 0 (done), or why the reference must "
           "compute it: 1 (a degenerate projection QP), 2 (an ill-conditioned or damped "
           "hand-on), 3 (a squeeze not reproducible to round-off). with_condition=False "
           "leaves NaN for the condition numbers it did not need.");
}

}  // namespace mh

void register_closed_chain(nanobind::module_ &mod);  // src/closed_chain.cpp
void register_ik(nanobind::module_ &m);  // src/ik.cpp

NB_MODULE(_cascade, mod) {
  mod.doc() =
      "The master-helper cascade in one compiled call per control step, the closed "
      "chain's sub-step loops and the planner's IK, on Pinocchio's C++ library (see "
      "masterhelper.control.compiled and src/README.md).";
  mod.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  mh::register_cascade(mod);
  mh::register_floor(mod);
  mh::register_run_loop(mod);
  mh::register_path(mod);
  mh::register_qp_allocator(mod);
  register_closed_chain(mod);
  register_ik(mod);
}
