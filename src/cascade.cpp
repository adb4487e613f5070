// masterhelper._cascade: the master-helper cascade (Gao & Cheng 1991, Section 5)
// in one compiled call per control step, and the Pinocchio closed chain's
// sub-step loop in one call per control period.
//
// The specification is masterhelper/controller.py (MasterHelperController.compute):
// this file computes the same numbers, to round-off, on the same pin.Model objects
// (taken from Python through the pin wheel's own boost::python converters).
// All dynamics and spatial algebra come from Pinocchio: rnea, difference,
// integrate, constraintDynamics, SE3 actions on joint motion subspaces.
//
// Built against the pin wheel's libpinocchio (exact same version as `pin` at run
// time), without -march=native, with nanobind's NOMINSIZE.

// Pinocchio first: it sets the Boost.MPL limits that boost::python then uses.
#include <pinocchio/fwd.hpp>
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/proximal.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/multibody/visitor.hpp>

#include <boost/python/extract.hpp>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/vector.h>

#include <Eigen/Dense>
#include <Eigen/SVD>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace nb = nanobind;

namespace {

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using Matrix6x = Data::Matrix6x;
using VectorXd = Eigen::VectorXd;
using MatrixXd = Eigen::MatrixXd;
// Task-space matrices: at most 6 x 6 (planar 3, spatial 6), no heap.
using SmallMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>;

using InVec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutVec = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutBool = nb::ndarray<bool, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutArray = nb::ndarray<double, nb::c_contig, nb::device::cpu>;
using InMatrix = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using InIndex = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

//: Condition numbers up to this one are taken from the eigenvalues of the
//: Jacobian's Gram matrix (relative round-off ~ eps cond^2 <= 2e-12); larger
//: ones from a singular value decomposition, as in the reference.
constexpr double kGramCondition = 1e2;
//: Square Jacobians with cond <= this (and <= max_condition) pass deficits on by
//: an LU solve of J^T f = deficit (relative round-off ~ eps cond <= 2e-12);
//: other hand-ons are left to the reference (see Cascade::transmit).
constexpr double kLuCondition = 1e4;
enum Status { kDone = 0, kProjection = 1, kIllConditioned = 2 };
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

template <class T>
T &extract_ref(nb::handle h, const char *what) {
  boost::python::extract<T &> ex(h.ptr());
  if (!ex.check())
    throw nb::type_error(
        (std::string(what) + ": expected the pinocchio object (is `import pinocchio` done, "
                             "and is masterhelper built against this pin version?)")
            .c_str());
  return ex();
}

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

struct ArmKernel {
  Model model;
  Data data;
  Data floor_data;
  pinocchio::FrameIndex frame_id = 0;
  pinocchio::JointIndex joint_id = 0;
  bool mimic = false;
  int nq = 0, nv = 0, q_off = 0, v_off = 0;
  double kp = 0.0, kd = 0.0;
  bool limited = false, identity_map = true, projected = false;
  VectorXd limit;
  MatrixXd L, Linv;  // limit map and its inverse (nv, nv)
  SmallMatrix chain;  // g_{i+1} M g_i dual action, task rows (dim, dim); empty for the last arm

  // Buffers.
  VectorXd q, v, q_d, v_d, a_d, dq, a, help, required, limited_required, clipped, tau, deficit,
      untransmitted, tmp;
  Matrix6x J6, J6_floor;
  MatrixXd J;  // task rows (dim, nv)
  Eigen::VectorXd f;  // (dim,)
  SmallMatrix gram;
  Eigen::SelfAdjointEigenSolver<SmallMatrix> eig;
  Eigen::PartialPivLU<SmallMatrix> lu;
  SmallMatrix inverse;
};

class Cascade {
 public:
  Cascade(std::vector<nb::object> models, std::vector<int64_t> tool_frames, InIndex rows,
          std::vector<InMatrix> chain, std::vector<double> kp, std::vector<double> kd,
          std::vector<InVec> limits, std::vector<bool> limited, std::vector<InMatrix> limit_maps,
          std::vector<InMatrix> limit_maps_inv, std::vector<bool> projected, double max_condition,
          bool master_only)
      : max_condition_(max_condition), master_only_(master_only) {
    const size_t m = models.size();
    if (m == 0) throw std::invalid_argument("models: a team needs at least one arm");
    auto same = [m](size_t n, const char *name) {
      if (n != m)
        throw std::invalid_argument(std::string(name) + ": expected one per arm (" +
                                    std::to_string(m) + "), got " + std::to_string(n));
    };
    same(tool_frames.size(), "tool_frames");
    same(kp.size(), "kp");
    same(kd.size(), "kd");
    same(limits.size(), "limits");
    same(limited.size(), "limited");
    same(limit_maps.size(), "limit_maps");
    same(limit_maps_inv.size(), "limit_maps_inv");
    same(projected.size(), "projected");
    if (chain.size() != m - 1)
      throw std::invalid_argument("chain: expected m - 1 = " + std::to_string(m - 1) +
                                  " matrices, got " + std::to_string(chain.size()));
    for (size_t k = 0; k < rows.shape(0); ++k) {
      const int64_t r = rows(k);
      if (r < 0 || r > 5) throw std::invalid_argument("rows: task rows must be in 0..5");
      rows_.push_back(static_cast<int>(r));
    }
    dim_ = static_cast<int>(rows_.size());
    if (dim_ < 1 || dim_ > 6) throw std::invalid_argument("rows: 1 to 6 task rows expected");

    arms_.resize(m);
    int q_off = 0, v_off = 0;
    for (size_t i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      arm.model = extract_ref<Model>(models[i], "models");
      arm.data = Data(arm.model);
      arm.floor_data = Data(arm.model);
      arm.nq = arm.model.nq;
      arm.nv = arm.model.nv;
      arm.q_off = q_off;
      arm.v_off = v_off;
      q_off += arm.nq;
      v_off += arm.nv;
      const int64_t fid = tool_frames[i];
      if (fid < 0 || fid >= static_cast<int64_t>(arm.model.nframes))
        throw std::invalid_argument("tool_frames: frame id " + std::to_string(fid) +
                                    " out of range for arm " + std::to_string(i));
      arm.frame_id = static_cast<pinocchio::FrameIndex>(fid);
      arm.joint_id = arm.model.frames[arm.frame_id].parentJoint;
      arm.mimic = arm.model.mimic_joint_supports[arm.joint_id].size() > 1;
      arm.kp = kp[i];
      arm.kd = kd[i];
      arm.limited = limited[i];
      arm.projected = projected[i];
      const int n = arm.nv;
      if (static_cast<int>(limits[i].shape(0)) != n)
        throw std::invalid_argument("limits: arm " + std::to_string(i) + " needs " +
                                    std::to_string(n) + " values");
      arm.limit = Eigen::Map<const VectorXd>(limits[i].data(), n);
      auto to_matrix = [n, i](const InMatrix &a, const char *name) {
        if (static_cast<int>(a.shape(0)) != n || static_cast<int>(a.shape(1)) != n)
          throw std::invalid_argument(std::string(name) + ": arm " + std::to_string(i) +
                                      " needs shape (" + std::to_string(n) + ", " +
                                      std::to_string(n) + ")");
        return MatrixXd(
            Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
                a.data(), n, n));
      };
      arm.L = to_matrix(limit_maps[i], "limit_maps");
      arm.Linv = to_matrix(limit_maps_inv[i], "limit_maps_inv");
      arm.identity_map = arm.L.isIdentity(0.0) && arm.Linv.isIdentity(0.0);
      if (i + 1 < m) {
        const InMatrix &c = chain[i];
        if (static_cast<int>(c.shape(0)) != dim_ || static_cast<int>(c.shape(1)) != dim_)
          throw std::invalid_argument("chain: link " + std::to_string(i) + " needs shape (" +
                                      std::to_string(dim_) + ", " + std::to_string(dim_) + ")");
        arm.chain = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic,
                                                   Eigen::RowMajor>>(c.data(), dim_, dim_);
      }
      for (VectorXd *x : {&arm.v, &arm.v_d, &arm.a_d, &arm.dq, &arm.a, &arm.help, &arm.required,
                          &arm.limited_required, &arm.clipped, &arm.tau, &arm.deficit,
                          &arm.untransmitted, &arm.tmp})
        x->setZero(n);
      arm.q.setZero(arm.nq);
      arm.q_d.setZero(arm.nq);
      arm.J6.setZero(6, n);
      arm.J6_floor.setZero(6, n);
      arm.J.setZero(dim_, n);
      arm.f.setZero(dim_);
      const int k = std::min(dim_, n);
      arm.gram.setZero(k, k);
      arm.eig = Eigen::SelfAdjointEigenSolver<SmallMatrix>(k);
      arm.lu = Eigen::PartialPivLU<SmallMatrix>(dim_);
    }
    nq_ = q_off;
    nv_ = v_off;
    handed_.setZero(dim_);
  }

  int nq() const { return nq_; }
  int nv() const { return nv_; }
  int m() const { return static_cast<int>(arms_.size()); }
  int dim() const { return dim_; }

  void set_outputs(OutVec tau, OutVec required, OutVec zero_payload, OutVec help, OutVec deficit,
                   OutBool saturated, OutArray wrench_missing, OutArray handed_on,
                   OutVec untransmitted, OutVec condition) {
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
    out_.tau = tau.data();
    out_.required = required.data();
    out_.zero_payload = zero_payload.data();
    out_.help = help.data();
    out_.deficit = deficit.data();
    out_.saturated = saturated.data();
    out_.wrench_missing = wrench_missing.data();
    out_.handed_on = handed_on.data();
    out_.untransmitted = untransmitted.data();
    out_.condition = condition.data();
    // Keep the arrays alive while their memory is written.
    owners_ = {nb::cast(tau), nb::cast(required), nb::cast(zero_payload), nb::cast(help),
               nb::cast(deficit), nb::cast(saturated), nb::cast(wrench_missing),
               nb::cast(handed_on), nb::cast(untransmitted), nb::cast(condition)};
    bound_ = true;
  }

  // One control step. Returns kDone, or (outputs partly written) the reason the
  // step must be computed by the reference: kProjection when a redundant limited
  // arm that hands on leaves its limits (the reference projects its deficit with
  // a QP), kIllConditioned when a hand-on is damped, rank-deficient or
  // non-square (see transmit()).
  int step(InVec q, InVec v, InVec q_d, InVec v_d, InVec a_d, bool with_condition) {
    if (!bound_) throw std::runtime_error("step: call set_outputs first");
    check_state(q, v, q_d, v_d, a_d);
    const size_t m = arms_.size();
    bool have_handed = false;
    for (size_t i = 0; i < m; ++i) {
      ArmKernel &arm = arms_[i];
      const int n = arm.nv;
      arm.q = Eigen::Map<const VectorXd>(q.data() + arm.q_off, arm.nq);
      arm.v = Eigen::Map<const VectorXd>(v.data() + arm.v_off, n);
      arm.q_d = Eigen::Map<const VectorXd>(q_d.data() + arm.q_off, arm.nq);
      arm.v_d = Eigen::Map<const VectorXd>(v_d.data() + arm.v_off, n);
      arm.a_d = Eigen::Map<const VectorXd>(a_d.data() + arm.v_off, n);
      // Feedback: a = a_d - kd (v - v_d) - kp (q ⊖ q_d).
      pinocchio::difference(arm.model, arm.q_d, arm.q, arm.dq);
      arm.a = arm.a_d - arm.kd * (arm.v - arm.v_d) - arm.kp * arm.dq;
      const VectorXd &own = pinocchio::rnea(arm.model, arm.data, arm.q, arm.v, arm.a);
      tool_jacobian(arm);
      if (have_handed)
        arm.help.noalias() = arm.J.transpose() * handed_;
      else
        arm.help.setZero();
      arm.required = own + arm.help;
      if (arm.projected && outside(arm)) return kProjection;
      clip(arm);
      // cond(J): exact when asked for (an eigen- or singular-value decomposition
      // per arm, more than the rest of the step); else NaN, and transmit()
      // guards its LU solve with the Frobenius bound |J|_F |J^-1|_F >= cond_2.
      double cond = with_condition ? condition_number(arm) : kNaN;

      double *w_miss = out_.wrench_missing + i * dim_;
      double *w_on = out_.handed_on + i * dim_;
      if (master_only_ || i + 1 == m) {
        arm.f.setZero();
        arm.untransmitted = arm.deficit;
        have_handed = false;
        Eigen::Map<VectorXd>(w_on, dim_).setZero();
      } else {
        if (!transmit(arm, cond)) return kIllConditioned;
        handed_.noalias() = arm.chain * arm.f;
        have_handed = true;
        Eigen::Map<VectorXd>(w_on, dim_) = handed_;
      }
      Eigen::Map<VectorXd>(w_miss, dim_) = arm.f;
      const int o = arm.v_off;
      Eigen::Map<VectorXd>(out_.tau + o, n) = arm.tau;
      Eigen::Map<VectorXd>(out_.required + o, n) = arm.required;
      Eigen::Map<VectorXd>(out_.zero_payload + o, n) = own;
      Eigen::Map<VectorXd>(out_.help + o, n) = arm.help;
      Eigen::Map<VectorXd>(out_.deficit + o, n) = arm.deficit;
      Eigen::Map<VectorXd>(out_.untransmitted + o, n) = arm.untransmitted;
      for (int j = 0; j < n; ++j) out_.saturated[o + j] = saturated_[j];
      out_.condition[i] = cond;
    }
    return kDone;
  }

  // Benchmark floor: per arm one rnea and one computeFrameJacobian (LOCAL) of its
  // tool, the same calls the Python floor makes, in a C++ loop. Returns the sum
  // of the torques' first entries (so the work cannot be optimised away).
  double floor(InVec q, InVec v, InVec a) {
    check_sizes(q.shape(0), v.shape(0), a.shape(0));
    double sink = 0.0;
    for (ArmKernel &arm : arms_) {
      arm.q = Eigen::Map<const VectorXd>(q.data() + arm.q_off, arm.nq);
      arm.v = Eigen::Map<const VectorXd>(v.data() + arm.v_off, arm.nv);
      arm.a = Eigen::Map<const VectorXd>(a.data() + arm.v_off, arm.nv);
      const VectorXd &tau = pinocchio::rnea(arm.model, arm.floor_data, arm.q, arm.v, arm.a);
      pinocchio::computeFrameJacobian(arm.model, arm.floor_data, arm.q, arm.frame_id,
                                      pinocchio::LOCAL, arm.J6_floor);
      sink += tau[0] + arm.J6_floor(0, 0);
    }
    return sink;
  }

 private:
  struct Outputs {
    double *tau = nullptr, *required = nullptr, *zero_payload = nullptr, *help = nullptr,
           *deficit = nullptr, *wrench_missing = nullptr, *handed_on = nullptr,
           *untransmitted = nullptr, *condition = nullptr;
    bool *saturated = nullptr;
  };

  void check_sizes(size_t nq, size_t nv, size_t na) const {
    if (nq != static_cast<size_t>(nq_) || nv != static_cast<size_t>(nv_) ||
        na != static_cast<size_t>(nv_))
      throw std::invalid_argument("state: expected q of " + std::to_string(nq_) +
                                  " values and v, a of " + std::to_string(nv_));
  }

  void check_state(const InVec &q, const InVec &v, const InVec &q_d, const InVec &v_d,
                   const InVec &a_d) const {
    check_sizes(q.shape(0), v.shape(0), a_d.shape(0));
    check_sizes(q_d.shape(0), v_d.shape(0), v_d.shape(0));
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
    for (int r = 0; r < dim_; ++r) arm.J.row(r) = arm.J6.row(rows_[r]);
  }

  static bool outside(ArmKernel &arm) {
    if (arm.identity_map)
      arm.tmp = arm.required;
    else
      arm.tmp.noalias() = arm.L * arm.required;
    return (arm.tmp.array().abs() > arm.limit.array()).any();
  }

  // The reference's clip (in the limits' coordinates).
  void clip(ArmKernel &arm) {
    const int n = arm.nv;
    saturated_.assign(n, false);
    if (!arm.limited) {
      arm.tau = arm.required;
      arm.deficit.setZero();
    } else {
      if (arm.identity_map)
        arm.limited_required = arm.required;
      else
        arm.limited_required.noalias() = arm.L * arm.required;
      for (int j = 0; j < n; ++j) {
        const double x = arm.limited_required[j], lim = arm.limit[j];
        const double c = std::min(std::max(x, -lim), lim);
        arm.clipped[j] = c;
        saturated_[j] = c != x;
      }
      if (arm.identity_map)
        arm.tau = arm.clipped;
      else
        arm.tau.noalias() = arm.Linv * arm.clipped;
      arm.deficit = arm.required - arm.tau;
    }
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

  // The reference's transmit(J, deficit, max_condition), where it is well posed:
  // f with J^T f = deficit for a square J with cond(J) <= min(1e4, max_condition),
  // by an LU solve (the reference's SVD least squares gives the same to
  // ~eps cond). cond: cond(J), or NaN if not computed yet; updated if computed.
  // Returns false where the reference's result is not reproducible to round-off
  // by another algorithm (a damped or rank-deficient hand-on: its result moves
  // with the SVD's own round-off, ~eps cond^2) or needs a non-square least
  // squares: the caller hands that step to the reference.
  bool transmit(ArmKernel &arm, double &cond) {
    const int n = arm.nv;
    if ((arm.deficit.array() == 0.0).all()) {  // nothing to pass on: f = 0 exactly
      arm.f.setZero();
      arm.untransmitted.setZero();
      return true;
    }
    const double lu_limit = std::min(kLuCondition, max_condition_);
    if (n != dim_ || cond > lu_limit) return false;
    arm.lu.compute(arm.J.transpose());
    if (!(cond <= lu_limit)) {
      // cond not computed: the Frobenius bound |J|_F |J^-1|_F >= cond_2 (J^-1 from
      // the LU just computed; cheaper than LU's rcond estimate). Within the limit,
      // the reference would not damp and the LU solve is accurate; otherwise the
      // exact cond decides.
      arm.inverse = arm.lu.inverse();
      if (!(arm.J.norm() * arm.inverse.norm() <= lu_limit)) {
        cond = condition_number(arm);
        if (!(cond <= lu_limit)) return false;
      }
    }
    arm.f = arm.lu.solve(arm.deficit);
    arm.untransmitted = arm.deficit;
    arm.untransmitted.noalias() -= arm.J.transpose() * arm.f;
    return true;
  }

  std::vector<ArmKernel> arms_;
  std::vector<int> rows_;
  std::vector<bool> saturated_;
  int dim_ = 6, nq_ = 0, nv_ = 0;
  double max_condition_;
  bool master_only_;
  VectorXd handed_;
  Outputs out_;
  std::vector<nb::object> owners_;
  bool bound_ = false;
};

}  // namespace

void register_closed_chain(nb::module_ &mod);  // src/closed_chain.cpp
void register_ik(nb::module_ &m);  // src/ik.cpp

NB_MODULE(_cascade, mod) {
  mod.doc() =
      "The master-helper cascade in one compiled call per control step, and the closed "
      "chain's sub-step loop, on Pinocchio's C++ library (see masterhelper.compiled).";
  mod.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  mod.attr("GRAM_CONDITION") = kGramCondition;
  mod.attr("LU_CONDITION") = kLuCondition;
  mod.attr("DONE") = int(kDone);
  mod.attr("PROJECTION") = int(kProjection);
  mod.attr("ILL_CONDITIONED") = int(kIllConditioned);

  nb::class_<Cascade>(mod, "Cascade",
                      "The team's cascade, taken once; step() runs one control step.")
      .def(nb::init<std::vector<nb::object>, std::vector<int64_t>, InIndex, std::vector<InMatrix>,
                    std::vector<double>, std::vector<double>, std::vector<InVec>,
                    std::vector<bool>, std::vector<InMatrix>, std::vector<InMatrix>,
                    std::vector<bool>, double, bool>(),
           nb::arg("models"), nb::arg("tool_frames"), nb::arg("rows"), nb::arg("chain"),
           nb::arg("kp"), nb::arg("kd"), nb::arg("limits"), nb::arg("limited"),
           nb::arg("limit_maps"), nb::arg("limit_maps_inv"), nb::arg("projected"),
           nb::arg("max_condition"), nb::arg("master_only"))
      .def_prop_ro("nq", &Cascade::nq)
      .def_prop_ro("nv", &Cascade::nv)
      .def_prop_ro("m", &Cascade::m)
      .def_prop_ro("dim", &Cascade::dim)
      .def("set_outputs", &Cascade::set_outputs, nb::arg("tau").noconvert(),
           nb::arg("required").noconvert(), nb::arg("zero_payload").noconvert(),
           nb::arg("help").noconvert(), nb::arg("deficit").noconvert(),
           nb::arg("saturated").noconvert(), nb::arg("wrench_missing").noconvert(),
           nb::arg("handed_on").noconvert(), nb::arg("untransmitted").noconvert(),
           nb::arg("condition").noconvert(),
           "Bind the flat output arrays that step() writes (kept alive by the kernel).")
      .def("step", &Cascade::step, nb::arg("q"), nb::arg("v"), nb::arg("q_d"), nb::arg("v_d"),
           nb::arg("a_d"), nb::arg("with_condition") = true,
           "One control step on flat arrays. Returns 0 (done), or why the reference must "
           "compute it: 1 (a redundant arm's deficit projection), 2 (an ill-conditioned, "
           "damped or non-square hand-on). with_condition=False leaves NaN for the "
           "condition numbers it did not need.")
      .def("floor", &Cascade::floor, nb::arg("q"), nb::arg("v"), nb::arg("a"),
           "Benchmark floor: rnea + computeFrameJacobian per arm, in a C++ loop.");

  register_closed_chain(mod);
  register_ik(mod);
}
