// An RTK-GPS fix of the antenna rather than of the body origin: the antenna sits at a fixed
// lever arm from base_link (on a mast, ahead of or behind the axle), so the fix says where the
// pose puts that point in the ENU frame.
//
//     e(T) = T * l - p_m = R l + t - p_m        (3-vector, metres)
//
// l is the antenna position in the body frame, p_m the measured ENU position. With l = 0 this
// is gtsam::GPSFactor; otherwise the error also depends on the rotation, through R l. GTSAM
// 4.1.1 has no lever-arm GPS factor, so this one is ours.
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

namespace vinept_gtsam {

class GpsLeverArmFactor : public gtsam::NoiseModelFactor1<gtsam::Pose3> {
 public:
  GpsLeverArmFactor(gtsam::Key pose, const gtsam::Point3 &measured, const gtsam::Point3 &lever_arm,
                    const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor1<gtsam::Pose3>(model, pose),
        measured_(measured),
        lever_arm_(lever_arm) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new GpsLeverArmFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose,
                              boost::optional<gtsam::Matrix &> H = boost::none) const override {
    // transformFrom's Jacobian is [-R [l]_x, R] for GTSAM's right perturbation [omega; v].
    return pose.transformFrom(lever_arm_, H) - measured_;
  }

  const gtsam::Point3 &measured() const { return measured_; }
  const gtsam::Point3 &lever_arm() const { return lever_arm_; }

 private:
  gtsam::Point3 measured_;
  gtsam::Point3 lever_arm_;
};

}  // namespace vinept_gtsam
