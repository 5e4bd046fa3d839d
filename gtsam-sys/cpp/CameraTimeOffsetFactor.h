// A landmark observed in a camera frame whose stamp is late by an unknown time offset τ: a
// camera driver stamps a frame when it reaches the host, tens of milliseconds after the
// exposure. The observation was taken into keyframe i's base_link through the motion up to its
// stamp, so the landmark is where base_link saw it τ earlier, when the rover stood v τ back along
// its track and turned ω τ less:
//
//     y = R_iᵀ (l - p_i)                          landmark in keyframe i's base_link
//     h = y + τ (ω × (y - c) + R_iᵀ v_i)           where it was seen τ before the stamp
//     e = [B_mᵀ h / |h| ; |h| - r_m]              bearing (tangent coordinates at the measured
//                                                 bearing, basis B_m) and range, as the
//                                                 bearing-range factor's covariance is expressed
//
// ω (the body's rate, keyframe frame) and c (where base_link was at the frames' stamps, keyframe
// frame) are constants of the factor; over τ, tens of milliseconds, velocity and rate are taken
// as constant. τ is one scalar variable shared by every observation. Along a straight row at
// constant speed a late camera shifts every landmark by v τ along the track, which the landmark
// positions absorb; τ becomes observable where the same landmarks are seen at other velocities:
// from both sides of a row (driven in opposite directions) and through turns.
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/geometry/Unit3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

namespace vinept_gtsam {

class CameraTimeOffsetFactor
    : public gtsam::NoiseModelFactor4<gtsam::Pose3, gtsam::Vector3, gtsam::Point3, double> {
 public:
  CameraTimeOffsetFactor(gtsam::Key pose_i, gtsam::Key velocity_i, gtsam::Key landmark,
                         gtsam::Key time_offset, const gtsam::Unit3 &bearing, double range,
                         const gtsam::Vector3 &angular_velocity, const gtsam::Point3 &stamp_position,
                         const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor4<gtsam::Pose3, gtsam::Vector3, gtsam::Point3, double>(
            model, pose_i, velocity_i, landmark, time_offset),
        basis_(bearing.basis()),
        range_(range),
        angular_velocity_(angular_velocity),
        stamp_position_(stamp_position) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new CameraTimeOffsetFactor(*this));
  }

  gtsam::Vector evaluateError(const gtsam::Pose3 &pose, const gtsam::Vector3 &velocity,
                              const gtsam::Point3 &landmark, const double &tau,
                              boost::optional<gtsam::Matrix &> H_pose = boost::none,
                              boost::optional<gtsam::Matrix &> H_velocity = boost::none,
                              boost::optional<gtsam::Matrix &> H_landmark = boost::none,
                              boost::optional<gtsam::Matrix &> H_tau = boost::none) const override {
    gtsam::Matrix36 y_pose;
    gtsam::Matrix3 y_landmark, u_rotation, u_velocity;
    const gtsam::Point3 y = pose.transformTo(landmark, y_pose, y_landmark);
    const gtsam::Vector3 u = pose.rotation().unrotate(velocity, u_rotation, u_velocity);
    const gtsam::Vector3 rate = angular_velocity_.cross(y - stamp_position_) + u;
    const gtsam::Vector3 h = y + tau * rate;
    const double r = h.norm();
    const gtsam::Vector3 direction = h / r;
    // d e / d h: the bearing's tangent coordinates, then the range.
    gtsam::Matrix3 e_h;
    e_h.topRows<2>() =
        basis_.transpose() * (gtsam::Matrix3::Identity() - direction * direction.transpose()) / r;
    e_h.row(2) = direction.transpose();
    const gtsam::Matrix3 h_y = gtsam::Matrix3::Identity() + tau * gtsam::skewSymmetric(angular_velocity_);
    if (H_pose) {
      gtsam::Matrix36 h_pose = h_y * y_pose;
      h_pose.leftCols<3>() += tau * u_rotation;  // Pose3's tangent is (rotation, translation)
      *H_pose = e_h * h_pose;
    }
    if (H_velocity) *H_velocity = e_h * (tau * u_velocity);
    if (H_landmark) *H_landmark = e_h * h_y * y_landmark;
    if (H_tau) *H_tau = e_h * rate;
    gtsam::Vector3 e;
    e.head<2>() = basis_.transpose() * direction;
    e(2) = r - range_;
    return e;
  }

 private:
  gtsam::Matrix32 basis_;  // the tangent basis of the measured bearing
  double range_;
  gtsam::Vector3 angular_velocity_;
  gtsam::Point3 stamp_position_;
};

}  // namespace vinept_gtsam
