// masterhelper._cascade, the closed chain's part: the plant's step loop for one
// control period in one call (masterhelper/sim/closed_chain.py, ClosedChain).
//
//   substeps     <- the "euler" loop of ClosedChain.advance (semi-implicit Euler,
//                   the constraints' own Baumgarte terms)
//   rk_substeps  <- masterhelper/sim/integrators.py: rk_substeps, project_velocity,
//                   project_position (projected explicit Runge-Kutta)
//
// Both run on the pin.Model / pin.Data / constraint objects created in Python
// (taken through the pin wheel's own boost::python converters) and leave them as
// the Python specification leaves them. All dynamics and spatial algebra come
// from Pinocchio: constraintDynamics, integrate, dDifference,
// forwardKinematics, the constraints' calc, log6, and the projection's solves
// with the KKT factorization each constraintDynamics call leaves in
// data.constraint_chol (ConstraintCholeskyDecomposition).

// Pinocchio first: it sets the Boost.MPL limits that boost::python then uses.
#include <pinocchio/fwd.hpp>
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/constraint-cholesky.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/proximal.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/spatial/explog.hpp>

#include <boost/python/extract.hpp>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "chain.hpp"
#include "kernel.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace nb = nanobind;

namespace mh {

Chain::Chain(nb::handle model_h, nb::handle data_h, nb::handle constraints_h,
             nb::handle constraint_datas_h, nb::handle settings_h)
    : model(extract_ref<Model>(model_h, "model")),
      data(extract_ref<Data>(data_h, "data")),
      cmodels(extract_ref<ConstraintModels>(constraints_h, "constraints")),
      cdatas(extract_ref<ConstraintDatas>(constraint_datas_h, "constraint_datas")),
      settings(extract_ref<Settings>(settings_h, "settings")) {
  if (cdatas.size() != cmodels.size())
    throw std::invalid_argument("constraint_datas: one per constraint model expected");
}

void euler_substeps(Chain &c, VectorXd &q, VectorXd &v, const VectorXd &tau, double dt, int n,
                    VectorXd &lambda_mean) {
  const Eigen::Index nq = c.model.nq, nv = c.model.nv;
  VectorXd q_next(nq), v_dt(nv);
  for (int k = 0; k < n; ++k) {
    const VectorXd &a =
        pinocchio::constraintDynamics(c.model, c.data, q, v, tau, c.cmodels, c.cdatas, c.settings);
    if (k == 0)
      lambda_mean = c.data.lambda_c;
    else
      lambda_mean += c.data.lambda_c;
    v += a * dt;
    v_dt = v * dt;
    pinocchio::integrate(c.model, q, v_dt, q_next);
    q.swap(q_next);
  }
  lambda_mean /= double(n);
}

ClosureProjector::ClosureProjector(Chain &c) : c_(c) {
  r6_.setZero(6 * c.cmodels.size());
  rhs_.setZero(r6_.size() + c.model.nv);
  q_next_.setZero(c.model.nq);
}

void ClosureProjector::project_velocity(VectorXd &v) {
  Data &data = c_.data;
  const Eigen::Index nc = r6_.size(), nv = c_.model.nv;
  rhs_.head(nc).setZero();
  rhs_.tail(nv).noalias() = data.M.selfadjointView<Eigen::Upper>() * v;
  data.constraint_chol.solveInPlace(rhs_);  // (., v - W J^T S^-1 J v)
  v = rhs_.tail(nv);
}

void ClosureProjector::project_position(VectorXd &q) {
  const Model &model = c_.model;
  Data &data = c_.data;
  const Eigen::Index nc = r6_.size(), nv = model.nv;
  pinocchio::forwardKinematics(model, data, q);
  residual();
  rhs_.head(nc) = r6_;
  rhs_.tail(nv).setZero();
  data.constraint_chol.solveInPlace(rhs_);  // (., W J^T S^-1 r)
  pinocchio::integrate(model, q, rhs_.tail(nv), q_next_);
  q.swap(q_next_);
  pinocchio::forwardKinematics(model, data, q);  // the placements and c1Mc2 at the result
  for (size_t k = 0; k < c_.cmodels.size(); ++k) c_.cmodels[k].calc(model, data, c_.cdatas[k]);
}

void ClosureProjector::residual() {
  const Model &model = c_.model;
  Data &data = c_.data;
  for (size_t k = 0; k < c_.cmodels.size(); ++k) {
    c_.cmodels[k].calc(model, data, c_.cdatas[k]);
    r6_.segment<6>(6 * k) = pinocchio::log6(c_.cdatas[k].c1Mc2).toVector();
  }
}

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

RkStepper::RkStepper(Chain &c, const MatrixXd &A, const VectorXd &b, std::vector<int> arms,
                     double viscous, double coulomb, double velocity_scale)
    : c_(c), A_(A), b_(b), arms_(std::move(arms)), viscous_(viscous), coulomb_(coulomb),
      velocity_scale_(velocity_scale), frictional_(viscous > 0.0 || coulomb > 0.0),
      projector_(c) {
  const Eigen::Index s = b.size();
  if (s < 1 || A.rows() != s || A.cols() != s)
    throw std::invalid_argument("A, b: a tableau of s stages needs A (s, s) and b (s,)");
  if (frictional_ && !(velocity_scale > 0.0))
    throw std::invalid_argument("velocity_scale: > 0 expected");
  const Eigen::Index nq = c.model.nq, nv = c.model.nv;
  dq_.resize(nv, s);
  acc_.resize(nv, s);
  Jd_ = MatrixXd::Zero(nv, nv);  // dDifference writes the joints' diagonal blocks only
  for (VectorXd *x : {&vi_, &taui_, &incr_, &v_end_}) x->resize(nv);
  qi_.resize(nq);
  q_end_.resize(nq);
}

void RkStepper::run(VectorXd &q, VectorXd &v, const VectorXd &tau, double h, int n,
                    VectorXd &lambda) {
  const Model &model = c_.model;
  Data &data = c_.data;
  const int s = static_cast<int>(b_.size());
  lambda.setZero(6 * c_.cmodels.size());
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < s; ++i) {
      if (i == 0) {
        qi_ = q;
        vi_ = v;
      } else {
        incr_.setZero();
        vi_.setZero();
        for (int j = 0; j < i; ++j) {
          incr_ += A_(i, j) * dq_.col(j);
          vi_ += A_(i, j) * acc_.col(j);
        }
        incr_ *= h;
        vi_ = v + h * vi_;
        pinocchio::integrate(model, q, incr_, qi_);
      }
      taui_ = tau;
      if (frictional_)
        for (int j : arms_)
          taui_[j] += -viscous_ * vi_[j] - coulomb_ * std::tanh(vi_[j] / velocity_scale_);
      acc_.col(i) = pinocchio::constraintDynamics(model, data, qi_, vi_, taui_, c_.cmodels,
                                                  c_.cdatas, c_.settings);
      lambda += b_(i) * data.lambda_c;
      if (i == 0) {
        // The step's velocity onto J(q) v = 0, with this call's factorization at q.
        projector_.project_velocity(v);
        dq_.col(i) = v;
      } else {
        pinocchio::dDifference(model, q, qi_, Jd_, pinocchio::ARG1);
        dq_.col(i).noalias() = Jd_ * vi_;
      }
    }
    incr_.setZero();
    v_end_.setZero();
    for (int i = 0; i < s; ++i) {
      incr_ += b_(i) * dq_.col(i);
      v_end_ += b_(i) * acc_.col(i);
    }
    incr_ *= h;
    v_end_ = v + h * v_end_;
    pinocchio::integrate(model, q, incr_, q_end_);
    // The positions back onto the closures, with the last stage's factorization.
    projector_.project_position(q_end_);
    q.swap(q_end_);
    v.swap(v_end_);
  }
  lambda /= double(n);
}

}  // namespace mh

namespace {

using mh::Chain;
using mh::InIndex;
using mh::InMatrix;
using mh::InVec;
using mh::OutVec;
using mh::VectorXd;
using mh::MatrixXd;

void check_state(const Chain &c, const InVec &q_in, const InVec &v_in, const InVec &tau_in,
                 const OutVec &q_out, const OutVec &v_out, const OutVec &lambda_mean, int n) {
  if (n < 1) throw std::invalid_argument("n: at least one sub-step");
  const size_t nq = c.model.nq, nv = c.model.nv;
  if (q_in.shape(0) != nq || q_out.shape(0) != nq)
    throw std::invalid_argument("q: expected " + std::to_string(nq) + " values");
  if (v_in.shape(0) != nv || v_out.shape(0) != nv || tau_in.shape(0) != nv)
    throw std::invalid_argument("v, tau: expected " + std::to_string(nv) + " values");
  if (lambda_mean.shape(0) != 6 * c.cmodels.size())
    throw std::invalid_argument("lambda_mean: expected " + std::to_string(6 * c.cmodels.size()) +
                                " values");
}

// The closed chain's "euler" sub-step loop for one control period.
void substeps(nb::handle model_h, nb::handle data_h, nb::handle constraints_h,
              nb::handle constraint_datas_h, nb::handle settings_h, InVec q_in, InVec v_in,
              InVec tau_in, double dt, int n, OutVec q_out, OutVec v_out, OutVec lambda_mean) {
  Chain c(model_h, data_h, constraints_h, constraint_datas_h, settings_h);
  check_state(c, q_in, v_in, tau_in, q_out, v_out, lambda_mean, n);
  const Eigen::Index nq = c.model.nq, nv = c.model.nv;
  VectorXd q = Eigen::Map<const VectorXd>(q_in.data(), nq);
  VectorXd v = Eigen::Map<const VectorXd>(v_in.data(), nv);
  const VectorXd tau = Eigen::Map<const VectorXd>(tau_in.data(), nv);
  VectorXd lambda;
  mh::euler_substeps(c, q, v, tau, dt, n, lambda);
  Eigen::Map<VectorXd>(q_out.data(), nq) = q;
  Eigen::Map<VectorXd>(v_out.data(), nv) = v;
  Eigen::Map<VectorXd>(lambda_mean.data(), lambda.size()) = lambda;
}

// integrators.rk_substeps: n projected explicit Runge-Kutta steps of size h.
void rk_substeps(nb::handle model_h, nb::handle data_h, nb::handle constraints_h,
                 nb::handle constraint_datas_h, nb::handle settings_h, InVec q_in, InVec v_in,
                 InVec tau_in, double h, int n, InMatrix A_in, InVec b_in, InIndex arms_in,
                 double viscous, double coulomb, double velocity_scale, OutVec q_out,
                 OutVec v_out, OutVec lambda_mean) {
  Chain c(model_h, data_h, constraints_h, constraint_datas_h, settings_h);
  check_state(c, q_in, v_in, tau_in, q_out, v_out, lambda_mean, n);
  const Eigen::Index nq = c.model.nq, nv = c.model.nv;
  const Eigen::Index s = b_in.shape(0);
  if (A_in.shape(0) != b_in.shape(0) || A_in.shape(1) != b_in.shape(0))
    throw std::invalid_argument("A, b: a tableau of s stages needs A (s, s) and b (s,)");
  MatrixXd A(s, s);
  for (Eigen::Index i = 0; i < s; ++i)
    for (Eigen::Index j = 0; j < s; ++j) A(i, j) = A_in(i, j);
  const VectorXd b = Eigen::Map<const VectorXd>(b_in.data(), s);
  mh::RkStepper stepper(c, A, b, mh::checked_indices(arms_in, nv, "arms"), viscous, coulomb,
                        velocity_scale);
  VectorXd q = Eigen::Map<const VectorXd>(q_in.data(), nq);
  VectorXd v = Eigen::Map<const VectorXd>(v_in.data(), nv);
  const VectorXd tau = Eigen::Map<const VectorXd>(tau_in.data(), nv);
  VectorXd lambda;
  stepper.run(q, v, tau, h, n, lambda);
  Eigen::Map<VectorXd>(q_out.data(), nq) = q;
  Eigen::Map<VectorXd>(v_out.data(), nv) = v;
  Eigen::Map<VectorXd>(lambda_mean.data(), lambda.size()) = lambda;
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
          nb::arg("arms"), nb::arg("viscous"), nb::arg("coulomb"), nb::arg("velocity_scale"),
          nb::arg("q_out").noconvert(), nb::arg("v_out").noconvert(),
          nb::arg("lambda_mean").noconvert(),
          "The closed chain's projected Runge-Kutta steps for one control period "
          "(masterhelper.sim.integrators.rk_substeps).");
}
