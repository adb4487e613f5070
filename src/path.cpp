// masterhelper._cascade's path sampling: the object's placements along a path, as
// arrays and as pin.SE3 objects, in one call instead of Python calls per sample.
//
// The specification is masterhelper/motion/trajectories.py: geodesic_poses is
// MinimumJerk.path's ``start * exp6(s xi)`` at every s (Pinocchio's exp6 and SE3
// product, as pin.exp6 and SE3.__mul__ call them); se3_list is
// ``[pin.SE3(R, p) for R, p in zip(rotations, translations)]``, made through the
// pin wheel's own boost::python converter of pinocchio::SE3 (the objects are
// ordinary pin.SE3).

#include "kernel.hpp"

#include <pinocchio/spatial/explog.hpp>
#include <pinocchio/spatial/se3.hpp>

#include <boost/python/object.hpp>

#include <stdexcept>
#include <string>

namespace mh {
namespace {

using SE3 = pinocchio::SE3;
using Matrix3R = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
using Matrix4R = Eigen::Matrix<double, 4, 4, Eigen::RowMajor>;
using InCube = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using OutCube = nb::ndarray<double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using OutMatrix = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

void check_shape(const char *what, bool ok, const std::string &want) {
  if (!ok) throw std::invalid_argument(std::string(what) + ": expected shape " + want);
}

// start * exp6(s_k xi) for every k: rotations_out (N, 3, 3), translations_out (N, 3).
void geodesic_poses(InMatrix start_h, InVec xi_in, InVec s, OutCube rotations_out,
                    OutMatrix translations_out) {
  const size_t n = s.shape(0);
  check_shape("start", start_h.shape(0) == 4 && start_h.shape(1) == 4, "(4, 4)");
  check_shape("xi", xi_in.shape(0) == 6, "(6,)");
  check_shape("rotations_out", rotations_out.shape(0) == n && rotations_out.shape(1) == 3 &&
                                   rotations_out.shape(2) == 3, "(N, 3, 3)");
  check_shape("translations_out", translations_out.shape(0) == n &&
                                      translations_out.shape(1) == 3, "(N, 3)");
  const Matrix4R H = Eigen::Map<const Matrix4R>(start_h.data());
  const SE3 start(H.topLeftCorner<3, 3>(), H.topRightCorner<3, 1>());
  const Eigen::Matrix<double, 6, 1> xi = Eigen::Map<const Eigen::Matrix<double, 6, 1>>(
      xi_in.data());
  for (size_t k = 0; k < n; ++k) {
    const Eigen::Matrix<double, 6, 1> step = s(k) * xi;
    const SE3 pose = start * pinocchio::exp6(pinocchio::Motion(step));
    Eigen::Map<Matrix3R>(rotations_out.data() + 9 * k) = pose.rotation();
    Eigen::Map<Eigen::Vector3d>(translations_out.data() + 3 * k) = pose.translation();
  }
}

// [pin.SE3(R_k, p_k) for every k], as a Python list.
nb::list se3_list(InCube rotations, InMatrix translations) {
  const size_t n = rotations.shape(0);
  check_shape("rotations", rotations.shape(1) == 3 && rotations.shape(2) == 3, "(N, 3, 3)");
  check_shape("translations", translations.shape(0) == n && translations.shape(1) == 3,
              "(N, 3) with the rotations' N");
  nb::list out;
  try {
    for (size_t k = 0; k < n; ++k) {
      const SE3 pose(Eigen::Map<const Matrix3R>(rotations.data() + 9 * k),
                     Eigen::Map<const Eigen::Vector3d>(translations.data() + 3 * k));
      const boost::python::object obj(pose);  // pinocchio's registered pin.SE3
      out.append(nb::borrow(obj.ptr()));
    }
  } catch (const boost::python::error_already_set &) {
    throw nb::python_error();  // the converter's own Python error (e.g. no pin.SE3)
  }
  return out;
}

}  // namespace

void register_path(nb::module_ &m) {
  m.def("geodesic_poses", &geodesic_poses, nb::arg("start"), nb::arg("xi"), nb::arg("s"),
        nb::arg("rotations_out").noconvert(), nb::arg("translations_out").noconvert(),
        "start * exp6(s[k] xi) for every k (masterhelper.motion.trajectories."
        "MinimumJerk.path): rotations into rotations_out (N, 3, 3), translations into "
        "translations_out (N, 3).");
  m.def("se3_list", &se3_list, nb::arg("rotations"), nb::arg("translations"),
        "[pin.SE3(R, p) for R, p in zip(rotations, translations)]: rotations (N, 3, 3), "
        "translations (N, 3).");
}

}  // namespace mh
