// The non-holonomic factor of a real rover: it travels along a direction a little off its
// base_link x axis, because the IMU (whose frame the graph calls base_link through the nominal
// mount) is not aligned with the wheels, and because its tyres side-slip by an angle that grows
// with the lateral force they carry (a linear tyre: slip angle ∝ lateral force). That lateral
// force per unit mass is what the accelerometer reads across the body, f: gravity's share on a
// cross-slope, the centripetal force in a turn. With the travel variable s = (a, c, k):
//
//     v_b = R^T v_n,      e = [v_b.y - (a - k f) v_b.x,  v_b.z - c v_b.x]
//
// a is the travel direction's angle to the left of x and c its angle above it (small angles,
// rad), k the side-slip per m/s² of lateral specific force (rad s²/m; the heading turns by
// k f away from the direction of travel, nose into the force). With s = 0 this is
// NonHolonomicFactor.
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

namespace vinept_gtsam {

class NonHolonomicSlipFactor
    : public gtsam::NoiseModelFactor3<gtsam::Pose3, gtsam::Vector3, gtsam::Vector3> {
 public:
  NonHolonomicSlipFactor(gtsam::Key pose, gtsam::Key velocity, gtsam::Key travel,
                         double lateral_force, const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor3<gtsam::Pose3, gtsam::Vector3, gtsam::Vector3>(model, pose,
                                                                               velocity, travel),
        lateral_force_(lateral_force) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new NonHolonomicSlipFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose, const gtsam::Vector3 &velocity,
                              const gtsam::Vector3 &travel,
                              boost::optional<gtsam::Matrix &> H_pose = boost::none,
                              boost::optional<gtsam::Matrix &> H_velocity = boost::none,
                              boost::optional<gtsam::Matrix &> H_travel = boost::none) const override {
    const gtsam::Matrix3 Rt = pose.rotation().matrix().transpose();
    const gtsam::Vector3 body = Rt * velocity;
    const double left = travel(0) - travel(2) * lateral_force_;
    // de/dv_b.
    gtsam::Matrix23 S;
    S << -left, 1.0, 0.0, -travel(1), 0.0, 1.0;
    if (H_pose) {
      // (R Exp(omega))^T v = Exp(-omega) v_b ~ v_b + [v_b]_x omega.
      gtsam::Matrix J = gtsam::Matrix::Zero(2, 6);
      J.block<2, 3>(0, 0) = S * gtsam::skewSymmetric(body);
      *H_pose = J;
    }
    if (H_velocity) *H_velocity = S * Rt;
    if (H_travel) {
      gtsam::Matrix J(2, 3);
      J << -body.x(), 0.0, lateral_force_ * body.x(), 0.0, -body.x(), 0.0;
      *H_travel = J;
    }
    return gtsam::Vector2(body.y() - left * body.x(), body.z() - travel(1) * body.x());
  }

 private:
  double lateral_force_;
};

}  // namespace vinept_gtsam
