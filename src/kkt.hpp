// The KKT polish shared by the compiled QPs (qp.cpp: the cascade's projection and
// squeeze; qp_allocator.cpp: the "qp" allocator): one direct solve of the
// equality-constrained problem on the active set a PROX-QP solve found, as
// masterhelper.control.kkt.polish does.
#pragma once

#include <Eigen/Dense>

#include <cmath>
#include <vector>

namespace mh {

//: A KKT system less well conditioned than this (LU's reciprocal condition
//: estimate) may give another solution than numpy's solve by more than 1e-10:
//: the step is routed to the reference.
constexpr double kKktRcond = 1e-8;
//: Rows within this of a bound (relative, 1 + |u - l|) are active (kkt.py's callers).
constexpr double kActiveTol = 1e-6;
//: polish(check=True)'s tolerance.
constexpr double kPolishTol = 1e-9;

// kkt.polish's KKT solve: sol = [x; y] of [[H, E^T], [E, 0]] [x; y] = [-g; r].
// Returns false if the system is degenerate (k > n) or numerically singular.
inline bool kkt_solve(const Eigen::MatrixXd &H, const Eigen::VectorXd &g,
                      const Eigen::MatrixXd &E, const Eigen::VectorXd &r, Eigen::VectorXd &sol) {
  const int n = static_cast<int>(H.rows()), k = static_cast<int>(E.rows());
  if (k > n) return false;
  Eigen::MatrixXd K = Eigen::MatrixXd::Zero(n + k, n + k);
  K.topLeftCorner(n, n) = H;
  K.topRightCorner(n, k) = E.transpose();
  K.bottomLeftCorner(k, n) = E;
  Eigen::VectorXd rhs(n + k);
  rhs.head(n) = -g;
  rhs.tail(k) = r;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu(K);
  if (!(lu.rcond() >= kKktRcond)) return false;
  sol = lu.solve(rhs);
  return sol.allFinite();
}

// The same for g = 0.
inline bool kkt_solve(const Eigen::MatrixXd &H, const Eigen::MatrixXd &E,
                      const Eigen::VectorXd &r, Eigen::VectorXd &sol) {
  return kkt_solve(H, Eigen::VectorXd::Zero(H.rows()), E, r, sol);
}

// The active rows of l <= C x <= u at x, as the reference's callers find them.
inline void active_rows(const Eigen::VectorXd &Cx, const Eigen::VectorXd &l,
                        const Eigen::VectorXd &u, std::vector<int> &rows,
                        std::vector<bool> &upper) {
  rows.clear();
  upper.clear();
  for (int j = 0; j < Cx.size(); ++j) {
    const double tol = kActiveTol * (1.0 + std::abs(u[j] - l[j]));
    const bool at_lo = std::abs(Cx[j] - l[j]) < tol, at_hi = std::abs(Cx[j] - u[j]) < tol;
    if (at_lo || at_hi) {
      rows.push_back(j);
      upper.push_back(at_hi && !at_lo);
    }
  }
}

// kkt.polish(check=True) with the equalities A x = b and the rows of C flagged in
// upper (held at u) or lower (at l; upper wins where both are set, as np.where).
enum class Polished {
  kKept,      // x is the polished point (polish returned it)
  kRejected,  // polish returned None (degenerate, or a check failed): keep the solver's
  kUnsure,    // numerically singular: numpy's answer is not reproducible, route
};
inline Polished polish_checked(const Eigen::MatrixXd &H, const Eigen::VectorXd &g,
                               const Eigen::MatrixXd &A, const Eigen::VectorXd &b,
                               const Eigen::MatrixXd &C, const Eigen::VectorXd &l,
                               const Eigen::VectorXd &u, const std::vector<char> &upper,
                               const std::vector<char> &lower, double tol, Eigen::VectorXd &x) {
  const int n = static_cast<int>(H.rows()), n_eq = static_cast<int>(A.rows());
  std::vector<int> act;
  for (int j = 0; j < static_cast<int>(C.rows()); ++j)
    if (upper[j] || lower[j]) act.push_back(j);
  const int k = n_eq + static_cast<int>(act.size());
  if (k > n) return Polished::kRejected;
  Eigen::MatrixXd E(k, n);
  Eigen::VectorXd r(k);
  E.topRows(n_eq) = A;
  r.head(n_eq) = b;
  for (size_t a = 0; a < act.size(); ++a) {
    E.row(n_eq + a) = C.row(act[a]);
    r[n_eq + a] = upper[act[a]] ? u[act[a]] : l[act[a]];
  }
  Eigen::VectorXd sol;
  if (!kkt_solve(H, g, E, r, sol)) return Polished::kUnsure;
  // The KKT residual, as polish measures it.
  Eigen::VectorXd res(n + k);
  res.head(n) = H * sol.head(n) + E.transpose() * sol.tail(k) + g;
  res.tail(k) = E * sol.head(n) - r;
  if (!(res.cwiseAbs().maxCoeff() <= tol)) return Polished::kRejected;
  const Eigen::VectorXd xs = sol.head(n);
  if (!act.empty()) {
    const Eigen::VectorXd Cx = C * xs;
    for (int j = 0; j < static_cast<int>(C.rows()); ++j)
      if (Cx[j] > u[j] + tol || Cx[j] < l[j] - tol) return Polished::kRejected;
    for (size_t a = 0; a < act.size(); ++a) {
      const double y = sol[n + n_eq + a];
      if (upper[act[a]] ? y < -tol : y > tol) return Polished::kRejected;
    }
  }
  x = xs;
  return Polished::kKept;
}

}  // namespace mh
