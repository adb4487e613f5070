// The benchmark's C++ floor (benchmarks/bench_cascade.py, column floor_cpp): per
// arm one rnea and one computeFrameJacobian (LOCAL) of its tool, the same calls
// the benchmark's Python floor makes, in one C++ loop. No part of a run uses it.

#include "kernel.hpp"

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <nanobind/stl/vector.h>

#include <stdexcept>
#include <vector>

namespace mh {
namespace {

class Floor {
 public:
  explicit Floor(const std::vector<ArmSpec> &specs) {
    if (specs.empty()) throw std::invalid_argument("arms: a team needs at least one arm");
    int q_off = 0, v_off = 0;
    for (size_t i = 0; i < specs.size(); ++i) {
      Arm arm;
      arm.model = extract_ref<Model>(specs[i].model, "arms.model");
      arm.data = Data(arm.model);
      if (specs[i].tool_frame < 0 ||
          specs[i].tool_frame >= static_cast<int64_t>(arm.model.nframes))
        throw std::invalid_argument("arms[" + std::to_string(i) + "].tool_frame: out of range");
      arm.frame = static_cast<pinocchio::FrameIndex>(specs[i].tool_frame);
      arm.q_off = q_off;
      arm.v_off = v_off;
      q_off += arm.model.nq;
      v_off += arm.model.nv;
      arm.J.setZero(6, arm.model.nv);
      arms_.push_back(std::move(arm));
    }
    nq_ = q_off;
    nv_ = v_off;
  }

  // Returns the sum of the torques' and Jacobians' first entries (so that the
  // work cannot be optimised away).
  double run(InVec q, InVec v, InVec a) {
    if (q.shape(0) != static_cast<size_t>(nq_) || v.shape(0) != static_cast<size_t>(nv_) ||
        a.shape(0) != static_cast<size_t>(nv_))
      throw std::invalid_argument("state: expected q of " + std::to_string(nq_) +
                                  " values and v, a of " + std::to_string(nv_));
    double sink = 0.0;
    for (Arm &arm : arms_) {
      const int nq = arm.model.nq, nv = arm.model.nv;
      const Eigen::Map<const VectorXd> qi(q.data() + arm.q_off, nq), vi(v.data() + arm.v_off, nv),
          ai(a.data() + arm.v_off, nv);
      const VectorXd &tau = pinocchio::rnea(arm.model, arm.data, qi, vi, ai);
      pinocchio::computeFrameJacobian(arm.model, arm.data, qi, arm.frame, pinocchio::LOCAL,
                                      arm.J);
      sink += tau[0] + arm.J(0, 0);
    }
    return sink;
  }

 private:
  struct Arm {
    Model model;
    Data data;
    pinocchio::FrameIndex frame = 0;
    int q_off = 0, v_off = 0;
    Data::Matrix6x J;
  };
  std::vector<Arm> arms_;
  int nq_ = 0, nv_ = 0;
};

}  // namespace

void register_floor(nb::module_ &mod) {
  nb::class_<Floor>(mod, "Floor",
                    "Benchmark floor: rnea + computeFrameJacobian per arm, in a C++ loop.")
      .def(nb::init<const std::vector<ArmSpec> &>(), nb::arg("arms"))
      .def("__call__", &Floor::run, nb::arg("q"), nb::arg("v"), nb::arg("a"));
}

}  // namespace mh
