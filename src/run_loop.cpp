// The whole run of the default configuration in compiled chunks: per control step
// the compiled cascade's step (Cascade::step through cascade_step), the rigid
// closed chain's period (RkStepper or euler_substeps, chain.hpp) and the log row
// written into the Recorder's preallocated arrays.
//
// Specified by masterhelper/sim/simulator.py, Simulator.run (its Python loop
// with the compiled cascade and a ClosedChain, no sensor, no outer loop); the
// Python side is masterhelper/sim/compiled_run.py. A step the kernel routes to
// the reference is computed by a Python callback into the same output arrays,
// as CompiledCascade.compute_flat does. RunLoop.run returns after a given wall
// time so that the caller can poll for interrupts and report progress.

#include "chain.hpp"
#include "kernel.hpp"

#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/spatial/explog.hpp>
#include <pinocchio/spatial/se3.hpp>

#include <nanobind/stl/pair.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace mh {
namespace {

using AnyArray = nb::ndarray<double, nb::c_contig, nb::device::cpu>;
using AnyBool = nb::ndarray<bool, nb::c_contig, nb::device::cpu>;
using Clock = std::chrono::steady_clock;

// How RunLoop.run returned.
enum Stop { kRunning = 0, kBadTorque = 1, kBadState = 2, kResidual = 3 };

class RunLoop {
 public:
  RunLoop(nb::object cascade, nb::object route, nb::handle model, nb::handle data,
          nb::handle constraints, nb::handle constraint_datas, nb::handle settings,
          int64_t object_joint, InIndex task_rows, nb::dict arrays, bool runge_kutta,
          InMatrix A, InVec b, InIndex arm_velocities, double viscous, double coulomb,
          double velocity_scale, double h, int periods, double max_residual, bool squeezed,
          double hold)
      : cascade_(std::move(cascade)), route_(std::move(route)),
        chain_(model, data, constraints, constraint_datas, settings),
        runge_kutta_(runge_kutta), h_(h), periods_(periods), max_residual_(max_residual),
        squeezed_(squeezed), hold_(hold) {
    const Model &mdl = chain_.model;
    if (object_joint < 1 || object_joint >= static_cast<int64_t>(mdl.njoints))
      throw std::invalid_argument("object_joint: out of range");
    object_joint_ = static_cast<pinocchio::JointIndex>(object_joint);
    if (periods < 1) throw std::invalid_argument("periods: at least one step per control period");
    m_ = static_cast<int>(chain_.cmodels.size());
    rows_ = checked_indices(task_rows, 6, "task_rows");
    dim_ = static_cast<int>(rows_.size());
    nq_ = mdl.nq;
    nv_ = mdl.nv;
    // Arrays: sizes from the chain and the reference's length.
    times_ = array(arrays, "times", 0, &N_);
    nqa_ = size_of(arrays, "q_meas");
    nva_ = size_of(arrays, "v_meas");
    if (nqa_ > nq_ || nva_ > nv_) throw std::invalid_argument("q_meas, v_meas: larger than the chain");
    q_state_ = array(arrays, "q", nq_);
    v_state_ = array(arrays, "v", nv_);
    tau_held_ = array(arrays, "tau_held", nv_);
    q_meas_ = array(arrays, "q_meas", nqa_);
    v_meas_ = array(arrays, "v_meas", nva_);
    q_d_ = array(arrays, "q_d", nqa_);
    v_d_ = array(arrays, "v_d", nva_);
    a_d_ = array(arrays, "a_d", nva_);
    tau_ = array(arrays, "tau", nva_);
    required_ = array(arrays, "required", nva_);
    zero_payload_ = array(arrays, "zero_payload", nva_);
    deficit_ = array(arrays, "deficit", nva_);
    untransmitted_ = array(arrays, "untransmitted", nva_);
    saturated_ = bools(arrays, "saturated", nva_);
    handed_on_ = array(arrays, "handed_on", size_t(m_) * dim_);
    n_members_ = size_of(arrays, "squeeze");
    squeeze_ = n_members_ ? array(arrays, "squeeze", n_members_) : nullptr;
    const size_t N = N_;
    Q_d_ = array(arrays, "Q_d", N * nqa_);
    V_d_ = array(arrays, "V_d", N * nva_);
    A_d_ = array(arrays, "A_d", N * nva_);
    ref_poses_ = array(arrays, "ref_poses", N * 16);
    log_t_ = array(arrays, "log_t", N - 1);
    log_q_ = array(arrays, "log_q", (N - 1) * nqa_);
    log_v_ = array(arrays, "log_v", (N - 1) * nva_);
    log_q_d_ = array(arrays, "log_q_d", (N - 1) * nqa_);
    log_tau_ = array(arrays, "log_tau", (N - 1) * nva_);
    log_required_ = array(arrays, "log_required", (N - 1) * nva_);
    log_zero_payload_ = array(arrays, "log_zero_payload", (N - 1) * nva_);
    log_deficit_ = array(arrays, "log_deficit", (N - 1) * nva_);
    log_untransmitted_ = array(arrays, "log_untransmitted", (N - 1) * nva_);
    log_saturated_ = bools(arrays, "log_saturated", (N - 1) * nva_);
    log_handed_on_ = array(arrays, "log_handed_on", (N - 1) * m_ * dim_);
    log_applied_ = array(arrays, "log_applied", (N - 1) * nva_);
    log_err_ = array(arrays, "log_err", (N - 1) * 6);
    log_pos_err_ = array(arrays, "log_pos_err", N - 1);
    log_rot_err_ = array(arrays, "log_rot_err", N - 1);
    log_res_p_ = array(arrays, "log_res_p", N - 1);
    log_res_r_ = array(arrays, "log_res_r", N - 1);
    log_wrenches_ = array(arrays, "log_wrenches", (N - 1) * m_ * dim_);
    log_poses_ = array(arrays, "log_poses", (N - 1) * 16);
    size_t log_squeeze_size = 0;
    log_squeeze_ = array(arrays, "log_squeeze", 0, &log_squeeze_size);
    if (squeezed_ && log_squeeze_size != (N - 1) * n_members_)
      throw std::invalid_argument("arrays[log_squeeze]: one column per squeeze output expected");
    // The cascade's inputs: views of the Python buffers, made once.
    owner_ = nb::cast(arrays);
    in_q_ = InVec(q_meas_, {nqa_}, owner_);
    in_v_ = InVec(v_meas_, {nva_}, owner_);
    in_q_d_ = InVec(q_d_, {nqa_}, owner_);
    in_v_d_ = InVec(v_d_, {nva_}, owner_);
    in_a_d_ = InVec(a_d_, {nva_}, owner_);
    q_ = Eigen::Map<const VectorXd>(q_state_, nq_);
    v_ = Eigen::Map<const VectorXd>(v_state_, nv_);
    tau_full_.setZero(nv_);
    if (runge_kutta_) {
      const Eigen::Index s = b.shape(0);
      if (A.shape(0) != b.shape(0) || A.shape(1) != b.shape(0))
        throw std::invalid_argument("A, b: a tableau of s stages needs A (s, s) and b (s,)");
      MatrixXd A_(s, s);
      for (Eigen::Index i = 0; i < s; ++i)
        for (Eigen::Index j = 0; j < s; ++j) A_(i, j) = A(i, j);
      stepper_ = std::make_unique<RkStepper>(
          chain_, A_, Eigen::Map<const VectorXd>(b.data(), s),
          checked_indices(arm_velocities, nv_, "arm_velocities"), viscous, coulomb,
          velocity_scale);
    }
  }

  // Steps k0, k0 + 1, ... up to (not including) k_end, returning after the step
  // during which `seconds` of wall time have passed. Returns (next step, Stop).
  std::pair<int64_t, int> run(int64_t k0, int64_t k_end, double seconds) {
    if (k0 < 0 || k_end > int64_t(N_) - 1 || k0 > k_end)
      throw std::invalid_argument("run: steps out of range");
    const auto start = Clock::now();
    const Model &model = chain_.model;
    Data &data = chain_.data;
    const size_t nqa = nqa_, nva = nva_, md = size_t(m_) * dim_;
    for (int64_t k = k0; k < k_end; ++k) {
      position_ = k;
      if (k > k0 && std::chrono::duration<double>(Clock::now() - start).count() >= seconds)
        return {k, kRunning};
      // Measure (the arms' part of the state) and take reference sample k.
      std::memcpy(q_meas_, q_.data(), nqa * sizeof(double));
      std::memcpy(v_meas_, v_.data(), nva * sizeof(double));
      std::memcpy(q_d_, Q_d_ + k * nqa, nqa * sizeof(double));
      std::memcpy(v_d_, V_d_ + k * nva, nva * sizeof(double));
      std::memcpy(a_d_, A_d_ + k * nva, nva * sizeof(double));
      const auto tic = Clock::now();
      const int status =
          cascade_step(cascade_, in_q_, in_v_, in_q_d_, in_v_d_, in_a_d_, false, hold_);
      if (status != 0) route_(status);  // the reference computes it into the same outputs
      controller_seconds_ += std::chrono::duration<double>(Clock::now() - tic).count();
      const auto tau = Eigen::Map<const VectorXd>(tau_, nva);
      if (!tau.allFinite()) return {k, kBadTorque};
      // Hold the torques over the period.
      tau_full_.head(nva) = tau;
      std::memcpy(tau_held_, tau_full_.data(), nv_ * sizeof(double));
      if (runge_kutta_)
        stepper_->run(q_, v_, tau_full_, h_, periods_, lambda_);
      else
        euler_substeps(chain_, q_, v_, tau_full_, h_, periods_, lambda_);
      double res_p = 0.0, res_r = 0.0;
      for (auto &cd : chain_.cdatas) {
        const Eigen::Matrix<double, 6, 1> e = pinocchio::log6(cd.c1Mc2).toVector();
        res_p = std::max(res_p, e.head<3>().norm());
        res_r = std::max(res_r, e.tail<3>().norm());
      }
      std::memcpy(q_state_, q_.data(), nq_ * sizeof(double));
      std::memcpy(v_state_, v_.data(), nv_ * sizeof(double));
      if (!q_.head(nqa).allFinite() || !v_.head(nva).allFinite()) return {k, kBadState};
      if (!runge_kutta_)  // the projection leaves data's placements at q_
        pinocchio::forwardKinematics(model, data, q_);
      const pinocchio::SE3 pose = data.oMi[object_joint_];
      const double *r = ref_poses_ + (k + 1) * 16;
      Eigen::Matrix3d R;
      R << r[0], r[1], r[2], r[4], r[5], r[6], r[8], r[9], r[10];
      const pinocchio::SE3 ref(R, Eigen::Vector3d(r[3], r[7], r[11]));
      const Eigen::Matrix<double, 6, 1> err = pinocchio::log6(ref.actInv(pose)).toVector();
      // Row k of the log.
      log_t_[k] = times_[k];
      std::memcpy(log_q_ + k * nqa, q_meas_, nqa * sizeof(double));
      std::memcpy(log_v_ + k * nva, v_meas_, nva * sizeof(double));
      std::memcpy(log_q_d_ + k * nqa, q_d_, nqa * sizeof(double));
      for (auto [from, to] : {std::pair{tau_, log_tau_}, {required_, log_required_},
                              {zero_payload_, log_zero_payload_}, {deficit_, log_deficit_},
                              {untransmitted_, log_untransmitted_}, {tau_, log_applied_}})
        std::memcpy(to + k * nva, from, nva * sizeof(double));
      std::memcpy(log_saturated_ + k * nva, saturated_, nva * sizeof(bool));
      std::memcpy(log_handed_on_ + k * md, handed_on_, md * sizeof(double));
      if (squeezed_ && n_members_)
        std::memcpy(log_squeeze_ + k * n_members_, squeeze_, n_members_ * sizeof(double));
      Eigen::Map<Eigen::Matrix<double, 6, 1>>(log_err_ + 6 * k) = err;
      log_pos_err_[k] = err.head<3>().norm();
      log_rot_err_[k] = err.tail<3>().norm();
      log_res_p_[k] = res_p;
      log_res_r_[k] = res_r;
      for (int i = 0; i < m_; ++i)
        for (int j = 0; j < dim_; ++j)
          log_wrenches_[k * md + i * dim_ + j] = -lambda_[6 * i + rows_[j]];
      Eigen::Map<Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(log_poses_ + 16 * k) =
          pose.toHomogeneousMatrix();
      if (res_p > max_residual_) return {k + 1, kResidual};
    }
    return {k_end, kRunning};
  }

  double controller_seconds() const { return controller_seconds_; }
  int64_t position() const { return position_; }

 private:
  size_t size_of(nb::dict arrays, const char *key) {
    if (!arrays.contains(key)) throw std::invalid_argument(std::string("arrays: no ") + key);
    return nb::cast<AnyArray>(arrays[key]).size();
  }
  double *array(nb::dict arrays, const char *key, size_t size, size_t *got = nullptr) {
    if (!arrays.contains(key)) throw std::invalid_argument(std::string("arrays: no ") + key);
    AnyArray a = nb::cast<AnyArray>(arrays[key]);
    if (got != nullptr)
      *got = a.size();
    else if (a.size() != size)
      throw std::invalid_argument(std::string("arrays[") + key + "]: expected " +
                                  std::to_string(size) + " values, got " +
                                  std::to_string(a.size()));
    keep_.push_back(nb::cast(a));
    return a.data();
  }
  bool *bools(nb::dict arrays, const char *key, size_t size) {
    if (!arrays.contains(key)) throw std::invalid_argument(std::string("arrays: no ") + key);
    AnyBool a = nb::cast<AnyBool>(arrays[key]);
    if (a.size() != size)
      throw std::invalid_argument(std::string("arrays[") + key + "]: expected " +
                                  std::to_string(size) + " values");
    keep_.push_back(nb::cast(a));
    return a.data();
  }

  nb::object cascade_, route_, owner_;
  std::vector<nb::object> keep_;
  Chain chain_;
  bool runge_kutta_;
  double h_;
  int periods_;
  double max_residual_;
  bool squeezed_;
  double hold_;
  pinocchio::JointIndex object_joint_ = 0;
  int m_ = 0, dim_ = 0;
  std::vector<int> rows_;
  Eigen::Index nq_ = 0, nv_ = 0;
  size_t N_ = 0, nqa_ = 0, nva_ = 0, n_members_ = 0;
  double *times_, *q_state_, *v_state_, *tau_held_, *q_meas_, *v_meas_, *q_d_, *v_d_, *a_d_;
  double *tau_, *required_, *zero_payload_, *deficit_, *untransmitted_, *handed_on_, *squeeze_;
  bool *saturated_, *log_saturated_;
  double *Q_d_, *V_d_, *A_d_, *ref_poses_;
  double *log_t_, *log_q_, *log_v_, *log_q_d_, *log_tau_, *log_required_, *log_zero_payload_,
      *log_deficit_, *log_untransmitted_, *log_handed_on_, *log_applied_, *log_err_,
      *log_pos_err_, *log_rot_err_, *log_res_p_, *log_res_r_, *log_wrenches_, *log_poses_,
      *log_squeeze_;
  InVec in_q_, in_v_, in_q_d_, in_v_d_, in_a_d_;
  VectorXd q_, v_, tau_full_, lambda_;
  std::unique_ptr<RkStepper> stepper_;
  double controller_seconds_ = 0.0;
  int64_t position_ = 0;  // the step being computed (or last computed)
};

}  // namespace

void register_run_loop(nb::module_ &mod) {
  mod.attr("RUN_RUNNING") = int(kRunning);
  mod.attr("RUN_BAD_TORQUE") = int(kBadTorque);
  mod.attr("RUN_BAD_STATE") = int(kBadState);
  mod.attr("RUN_RESIDUAL") = int(kResidual);
  nb::class_<RunLoop>(mod, "RunLoop",
                      "A whole run of the compiled cascade on the rigid closed chain, in "
                      "chunks (masterhelper.sim.compiled_run).")
      .def(nb::init<nb::object, nb::object, nb::handle, nb::handle, nb::handle, nb::handle,
                    nb::handle, int64_t, InIndex, nb::dict, bool, InMatrix, InVec, InIndex,
                    double, double, double, double, int, double, bool, double>(),
           nb::arg("cascade"), nb::arg("route"), nb::arg("model"), nb::arg("data"),
           nb::arg("constraints"), nb::arg("constraint_datas"), nb::arg("settings"),
           nb::arg("object_joint"), nb::arg("task_rows"), nb::arg("arrays"),
           nb::arg("runge_kutta"), nb::arg("A"), nb::arg("b"), nb::arg("arm_velocities"),
           nb::arg("viscous"), nb::arg("coulomb"), nb::arg("velocity_scale"), nb::arg("h"),
           nb::arg("periods"),
           nb::arg("max_residual"), nb::arg("squeezed"), nb::arg("hold"))
      .def("run", &RunLoop::run, nb::arg("k0"), nb::arg("k_end"), nb::arg("seconds"),
           "Steps k0.. until k_end or `seconds` of wall time; returns (next step, stop).")
      .def_prop_ro("controller_seconds", &RunLoop::controller_seconds,
                   "wall time in the cascade's steps [s]")
      .def_prop_ro("position", &RunLoop::position, "the step being (or last) computed");
}

}  // namespace mh
