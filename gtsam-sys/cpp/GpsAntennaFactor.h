// A GPS fix of the antenna through what of the GNSS set-up the graph estimates: the fix's stamp
// late by an unknown time offset τ (many drivers stamp a fix when its message arrives, 50-100 ms
// after the epoch it measured, and at a rover's 1 m/s that puts every fix 5-10 cm behind along
// the track), and the antenna off its nominal lever arm l by δ (a mast measured with a tape).
// The fix is placed, like PreintegratedGpsFactor, through the IMU motion preintegrated from
// keyframe i to its stamp (none for a fix at keyframe i), and the antenna is taken back τ along
// its own velocity:
//
//     x_t = predict(x_i, b_i; Δ_it)
//     a   = l + δ                                            the antenna in base_link
//     e   = p_t + R_t a - τ (v_t + R_t (ω × a)) - p_m
//         = p_t + R_t (I - τ [ω]×) a - τ v_t - p_m              (3-vector, metres)
//
// ω is the body's angular rate at the stamp (the gyroscope's, a constant of the factor); over τ,
// a tenth of a second, velocity and rate are taken as constant. τ (s) and δ (m, base_link) are
// each one variable shared by every fix; the factor has the keys of those estimated, in the
// order (pose_i, velocity_i, bias_i[, τ][, δ]). With neither it is PreintegratedGpsFactor.
//
// Observability: τ where the velocity changes (turns, starts and stops; along a straight row at
// constant speed it is one with an along-track offset of the whole trajectory); δ's x and y where
// the heading changes (the antenna swings about base_link in a turn; on a straight drive R_t δ
// is one with an offset of the whole trajectory), its z only through roll and pitch.
#pragma once

#include <gtsam/nonlinear/NonlinearFactor.h>

#include <vector>

#include "gtsam-sys/cpp/PreintegratedPrediction.h"

namespace vinept_gtsam {

class GpsAntennaFactor : public gtsam::NoiseModelFactor {
 public:
  // The calibrations this factor involves: the key of each, when the graph estimates it.
  struct Calibration {
    boost::optional<gtsam::Key> time_offset;
    boost::optional<gtsam::Key> lever_arm;
  };

  GpsAntennaFactor(gtsam::Key pose_i, gtsam::Key velocity_i, gtsam::Key bias_i,
                   const Calibration &calibration, const gtsam::PreintegratedImuMeasurements &pim,
                   const gtsam::Point3 &measured, const gtsam::Point3 &lever_arm,
                   const gtsam::Vector3 &angular_velocity, const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor(model, keys_of(pose_i, velocity_i, bias_i, calibration)),
        calibration_(calibration),
        pim_(pim),
        measured_(measured),
        lever_arm_(lever_arm),
        angular_velocity_(angular_velocity) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new GpsAntennaFactor(*this));
  }

  gtsam::Vector unwhitenedError(const gtsam::Values &values,
                                boost::optional<std::vector<gtsam::Matrix> &> H = boost::none) const override {
    std::size_t next = 0;
    const gtsam::Pose3 &pose = values.at<gtsam::Pose3>(keys()[next++]);
    const gtsam::Vector3 &velocity = values.at<gtsam::Vector3>(keys()[next++]);
    const auto &bias = values.at<gtsam::imuBias::ConstantBias>(keys()[next++]);
    const double tau = calibration_.time_offset ? values.at<double>(keys()[next++]) : 0.0;
    gtsam::Point3 antenna = lever_arm_;
    if (calibration_.lever_arm) antenna += values.at<gtsam::Vector3>(keys()[next++]);

    const PreintegratedPrediction x_t = predict_through(pim_, pose, velocity, bias);
    gtsam::Matrix39 position_state, attitude_state, velocity_state;
    const gtsam::Point3 &p = x_t.state.position(position_state);
    const gtsam::Rot3 &R = x_t.state.attitude(attitude_state);
    const gtsam::Vector3 &v = x_t.state.velocity(velocity_state);
    // The antenna τ before the stamp, in the body at the stamp: (I - τ [ω]×) a.
    const gtsam::Matrix3 turned_back =
        gtsam::Matrix3::Identity() - tau * gtsam::skewSymmetric(angular_velocity_);
    gtsam::Matrix3 arm_rotation, arm_point;
    const gtsam::Point3 arm = R.rotate(turned_back * antenna, arm_rotation, arm_point);
    if (H) {
      const gtsam::Matrix39 error_state =
          position_state + arm_rotation * attitude_state - tau * velocity_state;
      std::size_t j = 0;
      (*H)[j++] = error_state * x_t.pose;
      (*H)[j++] = error_state * x_t.velocity;
      (*H)[j++] = error_state * x_t.bias;
      if (calibration_.time_offset) (*H)[j++] = -(v + R.rotate(angular_velocity_.cross(antenna)));
      if (calibration_.lever_arm) (*H)[j++] = arm_point * turned_back;
    }
    return p + arm - tau * v - measured_;
  }


 private:
  static std::vector<gtsam::Key> keys_of(gtsam::Key pose_i, gtsam::Key velocity_i,
                                         gtsam::Key bias_i, const Calibration &calibration) {
    std::vector<gtsam::Key> keys{pose_i, velocity_i, bias_i};
    if (calibration.time_offset) keys.push_back(*calibration.time_offset);
    if (calibration.lever_arm) keys.push_back(*calibration.lever_arm);
    return keys;
  }

  Calibration calibration_;
  gtsam::PreintegratedImuMeasurements pim_;
  gtsam::Point3 measured_;
  gtsam::Point3 lever_arm_;          // the nominal antenna position, base_link
  gtsam::Vector3 angular_velocity_;  // ω at the stamp, body frame
};

}  // namespace vinept_gtsam
