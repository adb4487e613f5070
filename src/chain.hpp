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

// integrators.project: `iterations` Gauss-Newton steps on log6(c1Mc2) = 0 in the
// kinetic-energy metric, then the velocity's constraint-violating part removed,
// by solves with Pinocchio's factorization of the KKT matrix [[-mu I, J], [J^T, M]]
// (mu = `regularization`); J before the last step where the task rows' residual
// there was at most `tolerance`. Leaves data's placements and the constraint
// datas at the result.
class ClosureProjector {
 public:
  ClosureProjector(Chain &c, std::vector<int> rows, int iterations, double tolerance,
                   double regularization);
  void project(VectorXd &q, VectorXd &v);

 private:
  // integrators.closure_residual: r6_ from data's placements (constraint datas updated).
  void residual();

  Chain &c_;
  std::vector<int> rows_;
  int iterations_;
  double tolerance_, regularization_;
  pinocchio::ConstraintCholeskyDecompositionTpl<double, 0> kkt_;
  VectorXd r6_, rhs_, q_next_;
};

// integrators.rk_substeps: projected explicit Runge-Kutta steps of tableau (A, b)
// with joint friction -viscous v - coulomb tanh(v / velocity_scale) on `arms`.
class RkStepper {
 public:
  RkStepper(Chain &c, const MatrixXd &A, const VectorXd &b, std::vector<int> rows,
            std::vector<int> arms, double viscous, double coulomb, double velocity_scale,
            int iterations, double tolerance, double regularization);
  // n steps of size h from (q, v) under the held tau; q, v updated in place,
  // lambda_mean set to the b-weighted mean of lambda_c, (6 n_constraints,); data's
  // placements and the constraint datas left at the new q.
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
