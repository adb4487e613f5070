// masterhelper._cascade, the closed chain's part: the plant's step loop for one
// control period in one call (masterhelper/sim/closed_chain.py, ClosedChain).
//
//   substeps     <- the "euler" loop of ClosedChain.advance (semi-implicit Euler,
//                   the constraints' own Baumgarte terms)
//   rk_substeps  <- masterhelper/sim/integrators.py: rk_substeps and project
//                   (projected explicit Runge-Kutta)
//
// Both run on the pin.Model / pin.Data / constraint objects created in Python
// (taken through the pin wheel's own boost::python converters) and leave them as
// the Python specification leaves them. All dynamics and spatial algebra come
// from Pinocchio: constraintDynamics, integrate, dDifference, crba,
// computeJointJacobians, the constraints' calc/jacobian, log6.

// Pinocchio first: it sets the Boost.MPL limits that boost::python then uses.
#include <pinocchio/fwd.hpp>
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/proximal.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/spatial/explog.hpp>

#include <boost/python/extract.hpp>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "kernel.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Dense>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace nb = nanobind;

namespace {

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using VectorXd = Eigen::VectorXd;
using MatrixXd = Eigen::MatrixXd;
using ConstraintModels = pinocchio::RigidConstraintModelVector;
using ConstraintDatas = pinocchio::RigidConstraintDataVector;
using Settings = pinocchio::ProximalSettingsTpl<double>;

// The boundary's array types and pinocchio objects by reference: kernel.hpp's.
using mh::extract_ref;
using mh::InIndex;
using mh::InMatrix;
using mh::InVec;
using mh::OutVec;

// The chain's Python objects, checked against each other and the state's sizes.
struct Chain {
  const Model &model;
  Data &data;
  const ConstraintModels &cmodels;
  ConstraintDatas &cdatas;
  Settings &settings;

  Chain(nb::handle model_h, nb::handle data_h, nb::handle constraints_h,
        nb::handle constraint_datas_h, nb::handle settings_h)
      : model(extract_ref<Model>(model_h, "model")),
        data(extract_ref<Data>(data_h, "data")),
        cmodels(extract_ref<ConstraintModels>(constraints_h, "constraints")),
        cdatas(extract_ref<ConstraintDatas>(constraint_datas_h, "constraint_datas")),
        settings(extract_ref<Settings>(settings_h, "settings")) {
    if (cdatas.size() != cmodels.size())
      throw std::invalid_argument("constraint_datas: one per constraint model expected");
  }

  void check_state(const InVec &q_in, const InVec &v_in, const InVec &tau_in, const OutVec &q_out,
                   const OutVec &v_out, const OutVec &lambda_mean, int n) const {
    if (n < 1) throw std::invalid_argument("n: at least one sub-step");
    const size_t nq = model.nq, nv = model.nv;
    if (q_in.shape(0) != nq || q_out.shape(0) != nq)
      throw std::invalid_argument("q: expected " + std::to_string(nq) + " values");
    if (v_in.shape(0) != nv || v_out.shape(0) != nv || tau_in.shape(0) != nv)
      throw std::invalid_argument("v, tau: expected " + std::to_string(nv) + " values");
    if (lambda_mean.shape(0) != 6 * cmodels.size())
      throw std::invalid_argument("lambda_mean: expected " + std::to_string(6 * cmodels.size()) +
                                  " values");
  }
};

// The closed chain's "euler" sub-step loop for one control period: n times
// constraintDynamics, v += a dt, q = integrate(q, v dt); returns the mean of
// lambda_c over the sub-steps.
void substeps(nb::handle model_h, nb::handle data_h, nb::handle constraints_h,
              nb::handle constraint_datas_h, nb::handle settings_h, InVec q_in, InVec v_in,
              InVec tau_in, double dt, int n, OutVec q_out, OutVec v_out, OutVec lambda_mean) {
  Chain c(model_h, data_h, constraints_h, constraint_datas_h, settings_h);
  c.check_state(q_in, v_in, tau_in, q_out, v_out, lambda_mean, n);
  const Eigen::Index nq = c.model.nq, nv = c.model.nv;
  VectorXd q = Eigen::Map<const VectorXd>(q_in.data(), nq);
  VectorXd v = Eigen::Map<const VectorXd>(v_in.data(), nv);
  const VectorXd tau = Eigen::Map<const VectorXd>(tau_in.data(), nv);
  VectorXd q_next(nq), v_dt(nv);
  VectorXd lambda_sum;
  for (int k = 0; k < n; ++k) {
    const VectorXd &a =
        pinocchio::constraintDynamics(c.model, c.data, q, v, tau, c.cmodels, c.cdatas, c.settings);
    if (k == 0)
      lambda_sum = c.data.lambda_c;
    else
      lambda_sum += c.data.lambda_c;
    v += a * dt;
    v_dt = v * dt;
    pinocchio::integrate(c.model, q, v_dt, q_next);
    q.swap(q_next);
  }
  Eigen::Map<VectorXd>(q_out.data(), nq) = q;
  Eigen::Map<VectorXd>(v_out.data(), nv) = v;
  Eigen::Map<VectorXd>(lambda_mean.data(), lambda_sum.size()) = lambda_sum / double(n);
}

// integrators.project: `iterations` Gauss-Newton steps on log6(c1Mc2) = 0 in the
// kinetic-energy metric, then the velocity's constraint-violating part removed.
class Projector {
 public:
  Projector(Chain &c, std::vector<int> rows, int iterations)
      : c_(c), rows_(std::move(rows)), iterations_(iterations) {
    const Eigen::Index nv = c.model.nv, nc = static_cast<Eigen::Index>(rows_.size());
    J6_.setZero(6 * c.cmodels.size(), nv);
    J_.setZero(nc, nv);
    r_.setZero(nc);
    WJt_.setZero(nv, nc);
    q_next_.setZero(c.model.nq);
    r6_.setZero(6 * c.cmodels.size());
  }

  void project(VectorXd &q, VectorXd &v) {
    const Model &model = c_.model;
    Data &data = c_.data;
    const MatrixXd &M_upper = pinocchio::crba(model, data, q);
    M_ = M_upper;
    M_.triangularView<Eigen::StrictlyLower>() = M_.transpose();
    llt_.compute(M_);
    if (llt_.info() != Eigen::Success)
      throw std::runtime_error("project: the mass matrix is not positive definite");
    for (int it = 0; it <= iterations_; ++it) {
      closure(q);
      WJt_ = llt_.solve(J_.transpose());
      S_.noalias() = J_ * WJt_;
      s_llt_.compute(S_);
      if (it == iterations_) break;
      dq_.noalias() = WJt_ * s_llt_.solve(r_);
      pinocchio::integrate(model, q, dq_, q_next_);
      q.swap(q_next_);
    }
    Jv_.noalias() = J_ * v;
    v.noalias() -= WJt_ * s_llt_.solve(Jv_);
  }

 private:
  void closure(const VectorXd &q) {
    const Model &model = c_.model;
    Data &data = c_.data;
    pinocchio::computeJointJacobians(model, data, q);
    for (size_t k = 0; k < c_.cmodels.size(); ++k) {
      c_.cmodels[k].calc(model, data, c_.cdatas[k]);
      r6_.segment<6>(6 * k) = pinocchio::log6(c_.cdatas[k].c1Mc2).toVector();
    }
    J6_.setZero();
    pinocchio::getConstraintsJacobian(model, data, c_.cmodels, c_.cdatas, J6_);
    for (size_t i = 0; i < rows_.size(); ++i) {
      r_[i] = r6_[rows_[i]];
      J_.row(i) = J6_.row(rows_[i]);
    }
  }

  Chain &c_;
  std::vector<int> rows_;
  int iterations_;
  MatrixXd M_, J6_, J_, WJt_, S_;
  Eigen::LLT<MatrixXd> llt_, s_llt_;
  VectorXd r6_, r_, dq_, Jv_, q_next_;
};

std::vector<int> checked_indices(const InIndex &idx, int64_t size, const char *what) {
  std::vector<int> out;
  for (size_t k = 0; k < idx.shape(0); ++k) {
    const int64_t i = idx(k);
    if (i < 0 || i >= size)
      throw std::invalid_argument(std::string(what) + ": index " + std::to_string(i) +
                                  " out of range");
    out.push_back(static_cast<int>(i));
  }
  return out;
}

// integrators.rk_substeps: n projected explicit Runge-Kutta steps of size h,
// tableau (A, b), in the tangent space at each step's start; friction
// -viscous v - coulomb tanh(v / velocity_scale) on the joints `arms` at every
// stage's velocity. Returns the b-weighted mean of lambda_c.
void rk_substeps(nb::handle model_h, nb::handle data_h, nb::handle constraints_h,
                 nb::handle constraint_datas_h, nb::handle settings_h, InVec q_in, InVec v_in,
                 InVec tau_in, double h, int n, InMatrix A_in, InVec b_in, InIndex rows,
                 InIndex arms_in, double viscous, double coulomb, double velocity_scale,
                 int iterations, OutVec q_out, OutVec v_out,
                 OutVec lambda_mean) {
  Chain c(model_h, data_h, constraints_h, constraint_datas_h, settings_h);
  c.check_state(q_in, v_in, tau_in, q_out, v_out, lambda_mean, n);
  const Model &model = c.model;
  Data &data = c.data;
  const Eigen::Index nq = model.nq, nv = model.nv;
  const int s = static_cast<int>(b_in.shape(0));
  if (s < 1 || A_in.shape(0) != b_in.shape(0) || A_in.shape(1) != b_in.shape(0))
    throw std::invalid_argument("A, b: a tableau of s stages needs A (s, s) and b (s,)");
  if (iterations < 0) throw std::invalid_argument("iterations: >= 0 expected");
  const bool frictional = viscous > 0.0 || coulomb > 0.0;
  if (frictional && !(velocity_scale > 0.0))
    throw std::invalid_argument("velocity_scale: > 0 expected");
  const std::vector<int> arms = checked_indices(arms_in, nv, "arms");
  Projector projector(c, checked_indices(rows, 6 * int64_t(c.cmodels.size()), "rows"),
                      iterations);
  auto A = [&](int i, int j) { return A_in(i, j); };

  VectorXd q = Eigen::Map<const VectorXd>(q_in.data(), nq);
  VectorXd v = Eigen::Map<const VectorXd>(v_in.data(), nv);
  const VectorXd tau = Eigen::Map<const VectorXd>(tau_in.data(), nv);
  MatrixXd dq(nv, s), acc(nv, s);
  MatrixXd Jd = MatrixXd::Zero(nv, nv);  // dDifference writes the joints' diagonal blocks only
  VectorXd qi(nq), vi(nv), taui(nv), incr(nv), q_end(nq), v_end(nv);
  VectorXd lambda = VectorXd::Zero(6 * c.cmodels.size());
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < s; ++i) {
      if (i == 0) {
        qi = q;
        vi = v;
      } else {
        incr.setZero();
        vi.setZero();
        for (int j = 0; j < i; ++j) {
          incr += A(i, j) * dq.col(j);
          vi += A(i, j) * acc.col(j);
        }
        incr *= h;
        vi = v + h * vi;
        pinocchio::integrate(model, q, incr, qi);
      }
      taui = tau;
      if (frictional)
        for (int j : arms)
          taui[j] += -viscous * vi[j] - coulomb * std::tanh(vi[j] / velocity_scale);
      acc.col(i) = pinocchio::constraintDynamics(model, data, qi, vi, taui, c.cmodels, c.cdatas,
                                                 c.settings);
      lambda += b_in(i) * data.lambda_c;
      if (i == 0) {
        dq.col(i) = vi;
      } else {
        pinocchio::dDifference(model, q, qi, Jd, pinocchio::ARG1);
        dq.col(i).noalias() = Jd * vi;
      }
    }
    incr.setZero();
    v_end.setZero();
    for (int i = 0; i < s; ++i) {
      incr += b_in(i) * dq.col(i);
      v_end += b_in(i) * acc.col(i);
    }
    incr *= h;
    v_end = v + h * v_end;
    pinocchio::integrate(model, q, incr, q_end);
    projector.project(q_end, v_end);
    q.swap(q_end);
    v.swap(v_end);
  }
  Eigen::Map<VectorXd>(q_out.data(), nq) = q;
  Eigen::Map<VectorXd>(v_out.data(), nv) = v;
  Eigen::Map<VectorXd>(lambda_mean.data(), lambda.size()) = lambda / double(n);
}

}  // namespace

void register_closed_chain(nb::module_ &mod) {
  mod.def("substeps", &substeps, nb::arg("model"), nb::arg("data"), nb::arg("constraints"),
          nb::arg("constraint_datas"), nb::arg("settings"), nb::arg("q"), nb::arg("v"),
          nb::arg("tau"), nb::arg("dt"), nb::arg("n"), nb::arg("q_out").noconvert(),
          nb::arg("v_out").noconvert(), nb::arg("lambda_mean").noconvert(),
          "The closed chain's semi-implicit Euler sub-steps for one control period "
          "(ClosedChain.compiled_substeps).");
  mod.def("rk_substeps", &rk_substeps, nb::arg("model"), nb::arg("data"),
          nb::arg("constraints"), nb::arg("constraint_datas"), nb::arg("settings"), nb::arg("q"),
          nb::arg("v"), nb::arg("tau"), nb::arg("h"), nb::arg("n"), nb::arg("A"), nb::arg("b"),
          nb::arg("rows"), nb::arg("arms"), nb::arg("viscous"), nb::arg("coulomb"),
          nb::arg("velocity_scale"), nb::arg("iterations"),
          nb::arg("q_out").noconvert(), nb::arg("v_out").noconvert(),
          nb::arg("lambda_mean").noconvert(),
          "The closed chain's projected Runge-Kutta steps for one control period "
          "(masterhelper.sim.integrators.rk_substeps).");
}
