// The closed chain's integrators as C++ objects that keep their buffers between
// control periods: closed_chain.cpp's one-call entries (substeps, rk_substeps)
// build one per call, the whole-run loop (run_loop.cpp) keeps one for the run.
#pragma once

#include "kernel.hpp"

#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/proximal.hpp>

#include <Eigen/Cholesky>

#include <vector>

namespace mh {

using ConstraintModels = pinocchio::RigidConstraintModelVector;
using ConstraintDatas = pinocchio::RigidConstraintDataVector;
using Settings = pinocchio::ProximalSettingsTpl<double>;

// The chain's Python objects (pin.Model, pin.Data, the constraint models and
// datas, the solver settings), by reference, checked against each other.
struct Chain {
  const Model &model;
  Data &data;
  const ConstraintModels &cmodels;
  ConstraintDatas &cdatas;
  Settings &settings;

  Chain(nb::handle model_h, nb::handle data_h, nb::handle constraints_h,
        nb::handle constraint_datas_h, nb::handle settings_h);
};

// integrators.project_velocity and project_position: the closure projection on the
// factorization of the KKT matrix [[-mu I, J], [J^T, M]] that the last
// constraintDynamics call left in data.constraint_chol (mu = the solver settings'),
// so that it adds no factorization of its own.
class ClosureProjector {
 public:
  explicit ClosureProjector(Chain &c);
  // v <- v - W J^T S^-1 J v, with M, J of the last call (its configuration).
  void project_velocity(VectorXd &v);
  // One Gauss-Newton step on log6(c1Mc2) = 0 from q (kinematics computed here), then
  // data's placements and the constraint datas left at the result.
  void project_position(VectorXd &q);

 private:
  // integrators.closure_residual: r6_ from data's placements (constraint datas updated).
  void residual();

  Chain &c_;
  VectorXd r6_, rhs_, q_next_;
};

// integrators.rk_substeps: projected explicit Runge-Kutta steps of tableau (A, b)
// with joint friction -viscous v - coulomb tanh(v / velocity_scale) on `arms`.
class RkStepper {
 public:
  RkStepper(Chain &c, const MatrixXd &A, const VectorXd &b, std::vector<int> arms,
            double viscous, double coulomb, double velocity_scale);
  // n steps of size h from (q, v) under the held tau; q, v updated in place (v as a
  // step leaves it: its projection is the next step's), lambda_mean set to the
  // b-weighted mean of lambda_c, (6 n_constraints,); data's placements and the
  // constraint datas left at the new q.
  void run(VectorXd &q, VectorXd &v, const VectorXd &tau, double h, int n,
           VectorXd &lambda_mean);

 private:
  Chain &c_;
  MatrixXd A_;
  VectorXd b_;
  std::vector<int> arms_;
  double viscous_, coulomb_, velocity_scale_;
  bool frictional_;
  ClosureProjector projector_;
  MatrixXd dq_, acc_, Jd_;
  VectorXd qi_, vi_, taui_, incr_, q_end_, v_end_;
};

// The "euler" loop of ClosedChain.advance: n times constraintDynamics,
// v += a dt, q = integrate(q, v dt); lambda_mean the mean of lambda_c.
void euler_substeps(Chain &c, VectorXd &q, VectorXd &v, const VectorXd &tau, double dt, int n,
                    VectorXd &lambda_mean);

// Indices in [0, size), checked.
std::vector<int> checked_indices(const InIndex &idx, int64_t size, const char *what);

}  // namespace mh
