// The cascade's small QPs, in the compiled step: a redundant arm's deficit
// projection (control/projector.py, DeficitProjector) and the squeeze's internal
// moments (control/squeeze.py, least_z and solve_squeeze_qp), each solved by PROX-QP
// (proxsuite's own C++ headers, shipped in its wheel, with the reference's
// settings) and polished on the active set it found (control/kkt.py, polish):
// the polish makes the solution unique to round-off, so both sides agree to it
// although their solvers stop at 1e-10.

#include "kernel.hpp"
#include "kkt.hpp"

#include <proxsuite/proxqp/dense/dense.hpp>

#include <cmath>
#include <vector>

namespace mh {
namespace {

namespace pq = proxsuite::proxqp;
using proxsuite::nullopt;

}  // namespace

bool polish_kkt(const MatrixXd &H, const MatrixXd &E, const VectorXd &r, VectorXd &x) {
  VectorXd sol;
  if (!kkt_solve(H, E, r, sol)) return false;
  x = sol.head(H.rows());
  return true;
}

class DeficitQP {
 public:
  DeficitQP(int dim, int nv) : qp(dim, 0, nv) {
    qp.settings.eps_abs = 1e-10;
    qp.settings.eps_rel = 0.0;
    qp.settings.max_iter = 1000;
    qp.settings.verbose = false;
  }
  pq::dense::QP<double> qp;
  bool ready = false;
};

Projector::Projector(int nv, int dim) : nv_(nv), dim_(dim), qp_(new DeficitQP(dim, nv)) {}
Projector::~Projector() { delete qp_; }
Projector::Projector(Projector &&o) noexcept : nv_(o.nv_), dim_(o.dim_), qp_(o.qp_) {
  o.qp_ = nullptr;
}
Projector &Projector::operator=(Projector &&o) noexcept {
  if (this != &o) {
    delete qp_;
    nv_ = o.nv_;
    dim_ = o.dim_;
    qp_ = o.qp_;
    o.qp_ = nullptr;
  }
  return *this;
}

// min_f |J^T f|^2 s.t. -lim <= L (required - J^T f) <= lim, as DeficitProjector.__call__.
void Projector::operator()(const MatrixXd &J, const VectorXd &required, const ArmSpec &arm,
                           ProjectionResult &out) {
  out.kind = ProjectionResult::kNone;
  const VectorXd lim =
      arm.limit.unaryExpr([](double x) { return std::isfinite(x) ? x : 1e20; });
  const MatrixXd A = arm.limit_map * J.transpose();  // (nv, dim)
  const VectorXd b = arm.limit_map * required;
  const MatrixXd H = J * J.transpose();
  const VectorXd lo = b - lim, hi = b + lim;
  const VectorXd g = VectorXd::Zero(dim_);
  auto &qp = qp_->qp;
  const RowMatrixXd Hr = H, Ar = A;
  if (qp_->ready) {
    qp.update(Hr, g, nullopt, nullopt, Ar, lo, hi);
  } else {
    qp.init(Hr, g, nullopt, nullopt, Ar, lo, hi);
    qp_->ready = true;
  }
  qp.solve();
  if (qp.results.info.status != pq::QPSolverOutput::PROXQP_SOLVED) return;
  // Polish on the active set (check=False: the KKT solution as it is).
  VectorXd f = qp.results.x;
  std::vector<int> rows;
  std::vector<bool> upper;
  active_rows(A * f, lo, hi, rows, upper);
  MatrixXd E(rows.size(), dim_);
  VectorXd r(rows.size());
  for (size_t k = 0; k < rows.size(); ++k) {
    E.row(k) = A.row(rows[k]);
    r[k] = upper[k] ? hi[rows[k]] : lo[rows[k]];
  }
  if (!polish_kkt(H, E, r, f)) {
    out.kind = ProjectionResult::kRoute;
    return;
  }
  const VectorXd Af = A * f;
  for (int j = 0; j < nv_; ++j)
    if (Af[j] < lo[j] - 1e-9 * (1 + std::abs(lo[j])) || Af[j] > hi[j] + 1e-9 * (1 + std::abs(hi[j])))
      return;
  VectorXd limited = b - Af;
  out.saturated.resize(nv_);
  for (int j = 0; j < nv_; ++j) {
    limited[j] = std::min(std::max(limited[j], -arm.limit[j]), arm.limit[j]);
    out.saturated[j] = std::abs(limited[j]) >= arm.limit[j] * (1 - 1e-9);
  }
  out.tau = arm.limit_map_inv * limited;
  out.deficit = required - out.tau;
  out.f = f;
  out.kind = ProjectionResult::kProjected;
}

int least_z(const MatrixXd &A, const VectorXd &b_in, const MatrixXd &C, const VectorXd &l_in,
            const VectorXd &u_in, double scale, double accuracy, VectorXd &z) {
  const int n = static_cast<int>(A.cols() ? A.cols() : C.cols());
  const VectorXd b = b_in / scale, l = l_in / scale, u = u_in / scale;
  const int n_eq = static_cast<int>(A.rows()), n_in = static_cast<int>(C.rows());
  const MatrixXd H = MatrixXd::Identity(n, n);
  const VectorXd g = VectorXd::Zero(n);
  pq::dense::QP<double> qp(n, n_eq, n_in);
  qp.settings.eps_abs = accuracy;
  qp.settings.eps_rel = 0.0;
  qp.settings.verbose = false;
  using OM = proxsuite::optional<pq::dense::MatRef<double>>;
  using OV = proxsuite::optional<pq::dense::VecRef<double>>;
  const RowMatrixXd Hr = H, Ar = A, Cr = C;
  qp.init(OM(Hr), OV(g), n_eq ? OM(Ar) : OM(nullopt), n_eq ? OV(b) : OV(nullopt),
          n_in ? OM(Cr) : OM(nullopt), n_in ? OV(l) : OV(nullopt), n_in ? OV(u) : OV(nullopt));
  qp.solve();
  VectorXd x = qp.results.x;
  z = VectorXd::Zero(n);
  if (qp.results.info.status != pq::QPSolverOutput::PROXQP_SOLVED || !x.allFinite())
    return 0;  // no z: the pure member forces
  // Polish (check=True) on the active set found.
  std::vector<int> rows;
  std::vector<bool> upper;
  if (n_in) active_rows(C * x, l, u, rows, upper);
  const int k = static_cast<int>(rows.size());
  MatrixXd E(n_eq + k, n);
  VectorXd r(n_eq + k);
  if (n_eq) {
    E.topRows(n_eq) = A;
    r.head(n_eq) = b;
  }
  for (int j = 0; j < k; ++j) {
    E.row(n_eq + j) = C.row(rows[j]);
    r[n_eq + j] = upper[j] ? u[rows[j]] : l[rows[j]];
  }
  VectorXd sol;
  if (!kkt_solve(H, E, r, sol)) return 1;
  // The KKT residual, as polish(check=True) measures it.
  MatrixXd K = MatrixXd::Zero(n + E.rows(), n + E.rows());
  K.topLeftCorner(n, n) = H;
  K.topRightCorner(n, E.rows()) = E.transpose();
  K.bottomLeftCorner(E.rows(), n) = E;
  VectorXd rhs = VectorXd::Zero(n + E.rows());
  rhs.tail(E.rows()) = r;
  if (!((K * sol - rhs).cwiseAbs().maxCoeff() <= kPolishTol)) return 1;
  x = sol.head(n);
  if (k > 0) {
    const VectorXd Cx = C * x;
    for (int j = 0; j < n_in; ++j)
      if (Cx[j] > u[j] + kPolishTol || Cx[j] < l[j] - kPolishTol) return 1;
    for (int j = 0; j < k; ++j) {
      const double y = sol[n + n_eq + j];
      if (upper[j] ? y < -kPolishTol : y > kPolishTol) return 1;
    }
  }
  // solve_squeeze_qp's feasibility checks on the polished point.
  const double tol = 10 * accuracy * std::max(1.0, x.cwiseAbs().maxCoeff());
  if (n_eq && (A * x - b).cwiseAbs().maxCoeff() > tol) return 0;
  if (n_in) {
    const VectorXd Cx = C * x;
    for (int j = 0; j < n_in; ++j)
      if (Cx[j] < l[j] - tol || Cx[j] > u[j] + tol) return 0;
  }
  z = scale * x;
  return 0;
}

}  // namespace mh
