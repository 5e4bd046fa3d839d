// A landmark observed by the camera, through what of the camera's calibration the graph
// estimates. The observation was taken into keyframe i's base_link with the nominal mount
// (`/tf_static`), at the frame's stamp, and with the depth the camera reported; each of four
// calibrations, when estimated, undoes one of those:
//
//     y = R_iᵀ (l - p_i)                          landmark in keyframe i's base_link
//     x = y + τ' (ω × (y - c) + R_iᵀ v_i)          time offset τ' = τ + d t: where it was τ' before
//                                                 the stamp, t seconds after the clock drift's
//                                                 reference, d the camera clock's drift
//     h = a + k Exp(φ)ᵀ (x - a - R_c δ)            mount translation δ and rotation φ, depth
//                                                 scale k: how the nominal mount and the
//                                                 reported depth put it
//     e = [B_mᵀ h / |h| ; |h| - r_m]              bearing (tangent coordinates at the measured
//                                                 bearing, basis B_m) and range, as the
//                                                 bearing-range factor's covariance is expressed
//
// ω (the body's rate), c and R_c (where base_link was at the frames' stamps, and how it was
// turned) and a (where the camera's optical centre was) are constants of the factor, in
// keyframe i's base_link; over τ, tens of milliseconds, velocity and rate are taken as constant.
//
// τ (s) and d (s/s) are scalars; d is estimated only with τ. δ is where the true optical centre lies from the nominal one, in base_link
// (m). φ is the rotation vector that takes the nominal mount to the true one in
// base_link (true = Exp(φ) nominal); a Vector3 rather than a Rot3, since a mount is off by
// degrees at most, where the vector's chart is as good as the manifold's. k is the reported
// depth over the true one (a stereo camera's scale error: every point of the camera frame
// scaled about the optical centre). Each is one variable shared by every observation; the
// factor has the keys of those estimated, in the order
// (pose, landmark[, velocity, τ[, d]][, δ][, φ][, k]).
//
// A drift makes the offset grow along the campaign, so it is observable only where turns are
// spread over it; elsewhere its prior holds it at 0.
//
// Observability: a straight row at constant speed seen from one side cannot tell a late camera
// (v τ along the track), a yawed one (|x - a| φ_z along the track), one mounted off (δ) or a
// depth scale (|x - a| (k - 1) across it) from where the landmarks are; they become observable
// where the same landmarks are seen from both sides of the row (driven in opposite directions,
// they move the other way), at other ranges, and through turns (τ). The priors hold what the campaign leaves
// unobserved at the nominal value.
#pragma once

#include <gtsam/geometry/Pose3.h>
#include <gtsam/geometry/Rot3.h>
#include <gtsam/geometry/Unit3.h>
#include <gtsam/nonlinear/NonlinearFactor.h>

#include <vector>

namespace vinept_gtsam {

class CameraObservationFactor : public gtsam::NoiseModelFactor {
 public:
  // The calibrations this factor involves: the key of each, when the graph estimates it.
  struct Calibration {
    boost::optional<std::pair<gtsam::Key, gtsam::Key>> time_offset;  // (velocity_i, τ)
    boost::optional<gtsam::Key> clock_drift;                          // d, with τ only
    boost::optional<gtsam::Key> mount_translation;
    boost::optional<gtsam::Key> mount_rotation;
    boost::optional<gtsam::Key> depth_scale;
  };

  // What the camera saw: the measured bearing and range in keyframe i's base_link, and the
  // frames' motion and optical centre there, and how long after the clock drift's reference
  // the frames were stamped (s).
  struct Seen {
    gtsam::Unit3 bearing;
    double range;
    gtsam::Vector3 angular_velocity;
    gtsam::Point3 stamp_position;
    gtsam::Point3 camera_centre;
    gtsam::Rot3 stamp_rotation;
    double elapsed;
  };

  CameraObservationFactor(gtsam::Key pose_i, gtsam::Key landmark, const Calibration &calibration,
                          const Seen &seen, const gtsam::SharedNoiseModel &model)
      : gtsam::NoiseModelFactor(model, keys_of(pose_i, landmark, calibration)),
        calibration_(calibration),
        basis_(seen.bearing.basis()),
        seen_(seen) {}

  gtsam::NonlinearFactor::shared_ptr clone() const override {
    return gtsam::NonlinearFactor::shared_ptr(new CameraObservationFactor(*this));
  }

  gtsam::Vector unwhitenedError(const gtsam::Values &values,
                                boost::optional<std::vector<gtsam::Matrix> &> H = boost::none) const override {
    std::size_t next = 0;
    const gtsam::Pose3 &pose = values.at<gtsam::Pose3>(keys()[next++]);
    const gtsam::Point3 &landmark = values.at<gtsam::Point3>(keys()[next++]);
    gtsam::Matrix36 y_pose;
    gtsam::Matrix3 y_landmark;
    const gtsam::Point3 y = pose.transformTo(landmark, y_pose, y_landmark);

    // x and its Jacobians (through y for the pose and the landmark).
    gtsam::Vector3 x = y;
    gtsam::Matrix3 x_y = gtsam::Matrix3::Identity();
    gtsam::Matrix36 x_pose_extra = gtsam::Matrix36::Zero();
    gtsam::Matrix3 x_velocity;
    gtsam::Vector3 x_tau;
    if (calibration_.time_offset) {
      const gtsam::Vector3 &velocity = values.at<gtsam::Vector3>(keys()[next++]);
      double tau = values.at<double>(keys()[next++]);
      if (calibration_.clock_drift) tau += values.at<double>(keys()[next++]) * seen_.elapsed;
      gtsam::Matrix3 u_rotation, u_velocity;
      const gtsam::Vector3 u = pose.rotation().unrotate(velocity, u_rotation, u_velocity);
      x_tau = seen_.angular_velocity.cross(y - seen_.stamp_position) + u;
      x = y + tau * x_tau;
      x_y += tau * gtsam::skewSymmetric(seen_.angular_velocity);
      x_pose_extra.leftCols<3>() = tau * u_rotation;  // Pose3's tangent is (rotation, translation)
      x_velocity = tau * u_velocity;
    }

    // h and its Jacobians.
    gtsam::Vector3 z = x - seen_.camera_centre;
    if (calibration_.mount_translation)
      z -= seen_.stamp_rotation.rotate(values.at<gtsam::Vector3>(keys()[next++]));
    gtsam::Vector3 w = z;
    gtsam::Matrix3 w_z = gtsam::Matrix3::Identity(), w_phi;
    if (calibration_.mount_rotation) {
      const gtsam::Vector3 &phi = values.at<gtsam::Vector3>(keys()[next++]);
      gtsam::Matrix3 q_phi, w_q;
      const gtsam::Rot3 q = gtsam::Rot3::Expmap(phi, q_phi);
      w = q.unrotate(z, w_q, w_z);
      w_phi = w_q * q_phi;
    }
    double k = 1.0;
    if (calibration_.depth_scale) k = values.at<double>(keys()[next++]);
    const gtsam::Vector3 h = seen_.camera_centre + k * w;
    const gtsam::Matrix3 h_x = k * w_z;

    const double r = h.norm();
    const gtsam::Vector3 direction = h / r;
    // d e / d h: the bearing's tangent coordinates, then the range.
    gtsam::Matrix3 e_h;
    e_h.topRows<2>() =
        basis_.transpose() * (gtsam::Matrix3::Identity() - direction * direction.transpose()) / r;
    e_h.row(2) = direction.transpose();

    if (H) {
      const gtsam::Matrix3 e_x = e_h * h_x;
      std::size_t j = 0;
      (*H)[j++] = e_x * (x_y * y_pose + x_pose_extra);
      (*H)[j++] = e_x * x_y * y_landmark;
      if (calibration_.time_offset) {
        (*H)[j++] = e_x * x_velocity;
        (*H)[j++] = e_x * x_tau;
        if (calibration_.clock_drift) (*H)[j++] = e_x * x_tau * seen_.elapsed;
      }
      if (calibration_.mount_translation) (*H)[j++] = -e_x * seen_.stamp_rotation.matrix();
      if (calibration_.mount_rotation) (*H)[j++] = e_h * k * w_phi;
      if (calibration_.depth_scale) (*H)[j++] = e_h * w;
    }
    gtsam::Vector3 e;
    e.head<2>() = basis_.transpose() * direction;
    e(2) = r - seen_.range;
    return e;
  }

 private:
  static std::vector<gtsam::Key> keys_of(gtsam::Key pose, gtsam::Key landmark,
                                         const Calibration &calibration) {
    std::vector<gtsam::Key> keys{pose, landmark};
    if (calibration.time_offset) {
      keys.push_back(calibration.time_offset->first);
      keys.push_back(calibration.time_offset->second);
      if (calibration.clock_drift) keys.push_back(*calibration.clock_drift);
    }
    if (calibration.mount_translation) keys.push_back(*calibration.mount_translation);
    if (calibration.mount_rotation) keys.push_back(*calibration.mount_rotation);
    if (calibration.depth_scale) keys.push_back(*calibration.depth_scale);
    return keys;
  }

  Calibration calibration_;
  gtsam::Matrix32 basis_;  // the tangent basis of the measured bearing
  Seen seen_;
};

}  // namespace vinept_gtsam
