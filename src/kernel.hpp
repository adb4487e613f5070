// Shared declarations of masterhelper._cascade's sources: the array types of the
// nanobind boundary, taking pin.Model & co. from Python, the per-arm spec, the
// small QPs of the cascade (qp.cpp) and each source's register_<name>().
#pragma once

// Pinocchio first: it sets the Boost.MPL limits that boost::python then uses.
#include <pinocchio/fwd.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

#include <boost/python/extract.hpp>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <Eigen/Dense>

#include <cstdint>
#include <string>

namespace mh {

namespace nb = nanobind;

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using VectorXd = Eigen::VectorXd;
using MatrixXd = Eigen::MatrixXd;
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

using InVec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutVec = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutBool = nb::ndarray<bool, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using InMatrix = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using InIndex = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

// A pinocchio object (pin.Model, pin.Data, ...) made in Python, by reference.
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

// One arm of the cascade, as the reference (masterhelper.control.cascade) has it.
struct ArmSpec {
  nb::object model;        // pin.Model (the master's with the payload)
  int64_t tool_frame = 0;  // tool frame id in it
  double kp = 0.0, kd = 0.0;
  bool limited = false;    // has torque limits
  VectorXd limit;          // |L tau| <= limit (inf: that coordinate unlimited), (nv,)
  MatrixXd limit_map, limit_map_inv;  // L and L^-1, (nv, nv)
  bool projected = false;  // a redundant limited arm that hands on (DeficitProjector)
  MatrixXd chain;          // g_{i+1}Mg_i dual action, task rows (dim, dim); 0 x 0 for the last
};

// The KKT polish of masterhelper.control.kkt.polish, for g = 0 and no equality
// block given separately: min 1/2 x^T H x s.t. E x = r (E: the active rows).
// With check=false: x from the KKT system (least squares if it is exactly
// singular, as numpy.linalg.solve -> lstsq). Returns false where the result would
// not be reproducible to round-off (a KKT system with more rows than unknowns or
// numerically singular): the caller routes the step to the reference.
bool polish_kkt(const MatrixXd &H, const MatrixXd &E, const VectorXd &r, VectorXd &x);

// DeficitProjector.__call__ (control/projector.py): the smallest transmittable
// deficit of a redundant limited arm that fits its limits.
struct ProjectionResult {
  enum Kind { kNone, kProjected, kRoute } kind = kNone;
  VectorXd tau, deficit, f;
  Eigen::Matrix<bool, Eigen::Dynamic, 1> saturated;
};
class DeficitQP;  // proxsuite's dense QP, kept between calls as the reference keeps it
class Projector {
 public:
  Projector(int nv, int dim);
  ~Projector();
  Projector(Projector &&) noexcept;
  Projector &operator=(Projector &&) noexcept;
  void operator()(const MatrixXd &J, const VectorXd &required, const ArmSpec &arm,
                  ProjectionResult &out);

 private:
  int nv_, dim_;
  DeficitQP *qp_ = nullptr;
};

// Allocator._least_z + _solve_qp (control/allocator.py): argmin |z| s.t.
// A z = b, lo <= C z <= hi, in units of scale, PROX-QP then the KKT polish.
// Returns 0 (z set; zero where no z meets them all), or 1 where the polish
// failed its checks (z would be the solver's, reproducible only to its accuracy).
int least_z(const MatrixXd &A, const VectorXd &b, const MatrixXd &C, const VectorXd &lo,
            const VectorXd &hi, double scale, double accuracy, VectorXd &z);

// Cascade::step (cascade.cpp) of a _cascade.Cascade made in Python: the public
// entry the whole-run loop (run_loop.cpp) calls. Returns DONE (0) or the reason
// the reference must compute the step.
int cascade_step(nb::handle cascade, const InVec &q, const InVec &v, const InVec &q_d,
                 const InVec &v_d, const InVec &a_d, bool with_condition, double hold);

void register_cascade(nb::module_ &m);
void register_run_loop(nb::module_ &m);
void register_floor(nb::module_ &m);
void register_path(nb::module_ &m);  // path.cpp
void register_qp_allocator(nb::module_ &m);

}  // namespace mh
