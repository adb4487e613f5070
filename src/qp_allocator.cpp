// The "qp" allocator's split (control/qp.py, QPController.split) in the compiled
// module: the least squared joint torque meeting the object wrench within every
// limit, solved by PROX-QP (proxsuite's C++ headers, the reference's settings,
// warm-started from the previous step as the reference is, on a new solver object
// after reset() as the reference's) and polished on its
// active set (kkt.hpp, control/kkt.py polish). The polish makes the split unique
// to round-off, so both sides agree to it although their solvers stop at their
// accuracy. Where the split would be the solver's own point (no polish kept), or
// the main QP fails (the relaxed QP and its deficit), the step is routed: the
// caller (control/qp_compiled.py) has the reference compute it (for a failed main
// QP, the reference's relaxed fallback alone, as after its own failed solve).

#include "kernel.hpp"
#include "kkt.hpp"

#include <proxsuite/proxqp/dense/dense.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

namespace mh {
namespace {

namespace pq = proxsuite::proxqp;
using proxsuite::nullopt;

//: QP_EQUALITY_TOL, ACTIVE_TOL and POLISH_TOL of control/qp.py.
constexpr double kEqualityTol = 1e-6;
constexpr double kQpActiveTol = 1e-7;
constexpr double kQpPolishTol = 1e-9;

//: split()'s results.
enum Split { kDone = 0, kRouteUnpolished = 1, kRouteFailed = 2 };

class QPSplit {
 public:
  QPSplit(const InMatrix &G, const InIndex &nv, double regularization, double accuracy,
          int max_iter)
      : m_(static_cast<int>(nv.shape(0))), dim_(static_cast<int>(G.shape(0))),
        n_(static_cast<int>(G.shape(1))), reg_(regularization), accuracy_(accuracy),
        max_iter_(max_iter) {
    if (n_ != m_ * dim_) throw nb::value_error("G: expected shape (dim, dim m)");
    G_ = Eigen::Map<const RowMatrixXd>(G.data(), dim_, n_);
    int off = 0;
    for (int i = 0; i < m_; ++i) {
      nv_.push_back(static_cast<int>(nv(i)));
      off_.push_back(off);
      off += nv_.back();
    }
    nv_total_ = off;
    limits_.resize(m_);
  }

  // Arm i's finite limits: |L (tau0_i + J_i^T f_i)| <= lim, rows of its limit map.
  void add_limit(int i, const InMatrix &L, const InVec &lim) {
    if (i < 0 || i >= m_ || L.shape(1) != static_cast<size_t>(nv_[i]) ||
        L.shape(0) != lim.shape(0))
      throw nb::value_error("add_limit: bad arm index or shapes");
    if (built_) throw nb::value_error("add_limit: after the first split");
    Limit &lm = limits_[i];
    lm.row = n_in_;
    lm.L = Eigen::Map<const RowMatrixXd>(L.data(), L.shape(0), L.shape(1));
    lm.lim = Eigen::Map<const VectorXd>(lim.data(), lim.shape(0));
    n_in_ += static_cast<int>(lim.shape(0));
  }

  // The next split solves on a new PROX-QP object, as the reference's after its
  // reset(): init on the old one would keep its previous result (the warm start)
  // and proximal parameters (init cleans up only the statistics when warm-starting
  // with the previous result), so the split would depend on the splits before it.
  void reset() { ready_ = false; }

  // One split: F (dim m) from w_O (dim), tau0 (sum nv, side by side), J (dim, sum nv,
  // side by side). Returns kDone (F written) or why the reference must compute it.
  int split(const InVec &w_O, const InVec &tau0, const InMatrix &J, OutVec &F) {
    if (w_O.shape(0) != static_cast<size_t>(dim_) || tau0.shape(0) != static_cast<size_t>(nv_total_) ||
        J.shape(0) != static_cast<size_t>(dim_) || J.shape(1) != static_cast<size_t>(nv_total_) ||
        F.shape(0) != static_cast<size_t>(n_))
      throw nb::value_error("split: bad shapes");
    build();
    const Eigen::Map<const VectorXd> w(w_O.data(), dim_), t0(tau0.data(), nv_total_);
    const Eigen::Map<const RowMatrixXd> Jall(J.data(), dim_, nv_total_);
    // _torque_terms: H, g, C, l, u (off-diagonal blocks zero).
    double scale = std::max(1.0, w.cwiseAbs().maxCoeff());
    for (int i = 0; i < m_; ++i) {
      const auto Ji = Jall.middleCols(off_[i], nv_[i]);
      const auto ti = t0.segment(off_[i], nv_[i]);
      H_.block(i * dim_, i * dim_, dim_, dim_).noalias() = Ji * Ji.transpose();
      g_.segment(i * dim_, dim_).noalias() = Ji * ti;
      if (nv_[i]) scale = std::max(scale, ti.cwiseAbs().maxCoeff());
      const Limit &lm = limits_[i];
      const int k = static_cast<int>(lm.lim.size());
      if (!k) continue;
      C_.block(lm.row, i * dim_, k, dim_).noalias() = lm.L * Ji.transpose();
      const VectorXd base = lm.L * ti;
      l_.segment(lm.row, k) = -lm.lim - base;
      u_.segment(lm.row, k) = lm.lim - base;
    }
    H_.diagonal().array() += reg_;
    return solve(w, scale, F);
  }

  // The same split from the main QP's H, g, C, l, u already made for this state
  // (QPController.split_terms: H with its regularization) and the step's scale
  // (the largest of 1, |w_O| and |tau0_i|).
  int split_terms(const InVec &w_O, double scale, const InMatrix &H, const InVec &g,
                  const InMatrix &C, const InVec &l, const InVec &u, OutVec &F) {
    const size_t n = n_, k = n_in_;
    if (w_O.shape(0) != static_cast<size_t>(dim_) || H.shape(0) != n || H.shape(1) != n ||
        g.shape(0) != n || C.shape(0) != k || C.shape(1) != n || l.shape(0) != k ||
        u.shape(0) != k || F.shape(0) != n)
      throw nb::value_error("split_terms: bad shapes");
    if (!(scale >= 1.0)) throw nb::value_error("split_terms: scale must be >= 1");
    build();
    H_ = Eigen::Map<const RowMatrixXd>(H.data(), n_, n_);
    g_ = Eigen::Map<const VectorXd>(g.data(), n_);
    if (n_in_) {
      C_ = Eigen::Map<const RowMatrixXd>(C.data(), n_in_, n_);
      l_ = Eigen::Map<const VectorXd>(l.data(), n_in_);
      u_ = Eigen::Map<const VectorXd>(u.data(), n_in_);
    }
    return solve(Eigen::Map<const VectorXd>(w_O.data(), dim_), scale, F);
  }

  int n_in() const { return n_in_; }
  bool polished() const { return polished_; }
  double residual() const { return residual_; }
  int status() const { return status_; }

 private:
  int solve(const Eigen::Ref<const VectorXd> &w, double scale, OutVec &F) {
    const VectorXd b = w / scale, g = g_ / scale, l = l_ / scale, u = u_ / scale;
    // proxsuite takes row-major matrices (the Python binding's numpy arrays).
    const RowMatrixXd Hr = H_, Cr = C_;
    using OM = proxsuite::optional<pq::dense::MatRef<double>>;
    using OV = proxsuite::optional<pq::dense::VecRef<double>>;
    const bool lim = n_in_ > 0;
    if (ready_) {
      qp_->update(OM(Hr), OV(g), OM(nullopt), OV(b), lim ? OM(Cr) : OM(nullopt),
                  lim ? OV(l) : OV(nullopt), lim ? OV(u) : OV(nullopt));
    } else {
      new_qp();
      qp_->init(OM(Hr), OV(g), OM(Gr_), OV(b), lim ? OM(Cr) : OM(nullopt),
                lim ? OV(l) : OV(nullopt), lim ? OV(u) : OV(nullopt));
      ready_ = true;
    }
    qp_->solve();
    status_ = static_cast<int>(qp_->results.info.status);
    polished_ = false;
    if (qp_->results.info.status != pq::QPSolverOutput::PROXQP_SOLVED) {
      ready_ = false;  // the reference cold-starts the next step
      return kRouteFailed;
    }
    VectorXd x = qp_->results.x;
    const VectorXd &z = qp_->results.z;
    std::vector<char> upper(n_in_), lower(n_in_);
    for (int j = 0; j < n_in_; ++j) {
      upper[j] = z[j] > 0;
      lower[j] = z[j] < 0;
    }
    Polished p = polish_checked(H_, g, G_, b, C_, l, u, upper, lower, kQpPolishTol, x);
    if (p == Polished::kRejected && lim) {  // the active set the primal shows
      const VectorXd Cx = C_ * qp_->results.x;
      for (int j = 0; j < n_in_; ++j) {
        upper[j] = Cx[j] >= u[j] - kQpActiveTol;
        lower[j] = Cx[j] <= l[j] + kQpActiveTol;
      }
      p = polish_checked(H_, g, G_, b, C_, l, u, upper, lower, kQpPolishTol, x);
    }
    if (p != Polished::kKept) {
      // The split would be the solver's point, known to its accuracy only; a failed
      // one also makes the reference cold-start the next step.
      residual_ = (G_ * qp_->results.x - b).cwiseAbs().maxCoeff() * scale;
      if (!(residual_ <= kEqualityTol)) {
        ready_ = false;
        return kRouteFailed;
      }
      return kRouteUnpolished;
    }
    polished_ = true;
    residual_ = (G_ * x - b).cwiseAbs().maxCoeff() * scale;
    if (!(residual_ <= kEqualityTol)) {
      ready_ = false;
      return kRouteFailed;
    }
    Eigen::Map<VectorXd>(F.data(), n_) = scale * x;
    return kDone;
  }

  struct Limit {
    int row = 0;
    MatrixXd L;
    VectorXd lim;
  };

  void build() {
    if (built_) return;
    built_ = true;
    H_ = MatrixXd::Zero(n_, n_);
    g_ = VectorXd::Zero(n_);
    C_ = MatrixXd::Zero(n_in_, n_);
    l_ = VectorXd::Zero(n_in_);
    u_ = VectorXd::Zero(n_in_);
    Gr_ = G_;
  }

  // A new PROX-QP object with the reference's settings (control/qp.py _new_qp).
  void new_qp() {
    qp_.reset(new pq::dense::QP<double>(n_, dim_, n_in_));
    qp_->settings.eps_abs = accuracy_;
    qp_->settings.eps_rel = 0.0;
    qp_->settings.max_iter = max_iter_;
    qp_->settings.verbose = false;
    qp_->settings.initial_guess = pq::InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
  }

  int m_, dim_, n_, nv_total_ = 0, n_in_ = 0;
  double reg_, accuracy_;
  int max_iter_;
  std::vector<int> nv_, off_;
  std::vector<Limit> limits_;
  MatrixXd G_, H_, C_;
  RowMatrixXd Gr_;
  VectorXd g_, l_, u_;
  std::unique_ptr<pq::dense::QP<double>> qp_;
  bool built_ = false, ready_ = false, polished_ = false;
  double residual_ = 0.0;
  int status_ = 0;
};

}  // namespace

void register_qp_allocator(nb::module_ &mod) {
  mod.attr("QP_DONE") = int(kDone);
  mod.attr("QP_UNPOLISHED") = int(kRouteUnpolished);
  mod.attr("QP_FAILED") = int(kRouteFailed);
  nb::class_<QPSplit>(mod, "QPSplit",
                      "The qp allocator's split (see masterhelper.control.qp_compiled).")
      .def(nb::init<const InMatrix &, const InIndex &, double, double, int>(), nb::arg("G"),
           nb::arg("nv"), nb::arg("regularization"), nb::arg("accuracy"),
           nb::arg("max_iter"))
      .def("add_limit", &QPSplit::add_limit, nb::arg("arm"), nb::arg("limit_map_rows"),
           nb::arg("limit"))
      .def("reset", &QPSplit::reset,
           "Cold-start the next split on a new PROX-QP object (no history).")
      .def("split", &QPSplit::split, nb::arg("w_O"), nb::arg("tau0"), nb::arg("J"),
           nb::arg("F").noconvert(),
           "One split into F. Returns QP_DONE, or QP_UNPOLISHED (no polish kept: the "
           "solver's point) / QP_FAILED (the main QP failed) for the reference to compute.")
      .def("split_terms", &QPSplit::split_terms, nb::arg("w_O"), nb::arg("scale"),
           nb::arg("H"), nb::arg("g"), nb::arg("C"), nb::arg("l"), nb::arg("u"),
           nb::arg("F").noconvert(),
           "split from the main QP's H, g, C, l, u (QPController.split_terms) and the "
           "step's scale; same returns.")
      .def_prop_ro("n_in", &QPSplit::n_in)
      .def_prop_ro("polished", &QPSplit::polished)
      .def_prop_ro("residual", &QPSplit::residual, "|G F - w_O|_inf of the last split")
      .def_prop_ro("status", &QPSplit::status, "PROX-QP's status of the last solve");
}

}  // namespace mh
