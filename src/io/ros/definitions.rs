//! `ros2msg` schema text for the types vinept writes: each type's fields, then every type it
//! uses, each after a line of 80 `=` and `MSG: package/Type`, as rosbag2 and Foxglove write them.

const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const HEADER: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
);
const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
const QUATERNION: (&str, &str) = (
    "geometry_msgs/Quaternion",
    "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
);
const TRANSFORM: (&str, &str) = (
    "geometry_msgs/Transform",
    "Vector3 translation\nQuaternion rotation\n",
);
const TRANSFORM_STAMPED: (&str, &str) = (
    "geometry_msgs/TransformStamped",
    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
);
const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
const POSE: (&str, &str) = (
    "geometry_msgs/Pose",
    "Point position\nQuaternion orientation\n",
);
const POSE_WITH_COVARIANCE: (&str, &str) = (
    "geometry_msgs/PoseWithCovariance",
    "Pose pose\nfloat64[36] covariance\n",
);
const TWIST: (&str, &str) = ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n");
const TWIST_WITH_COVARIANCE: (&str, &str) = (
    "geometry_msgs/TwistWithCovariance",
    "Twist twist\nfloat64[36] covariance\n",
);
const NAV_SAT_STATUS: (&str, &str) = ("sensor_msgs/NavSatStatus", "int8 status\nuint16 service\n");
const ROI: (&str, &str) = (
    "sensor_msgs/RegionOfInterest",
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
);

const IMAGE: &str = "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n";
const COMPRESSED_IMAGE: &str = "std_msgs/Header header\nstring format\nuint8[] data\n";
const CAMERA_INFO: &str =
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n";
const IMU: &str = "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n";
const NAV_SAT_FIX: &str = "std_msgs/Header header\nNavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type\n";
const MAGNETIC_FIELD: &str = "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\nfloat64[9] magnetic_field_covariance\n";
const ODOMETRY: &str = "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n";
const TF_MESSAGE: &str = "geometry_msgs/TransformStamped[] transforms\n";

fn compose(main: &str, deps: &[(&str, &str)]) -> String {
    let mut text = main.to_string();
    for (name, body) in deps {
        text.push_str(&"=".repeat(80));
        text.push_str(&format!("\nMSG: {name}\n{body}"));
    }
    text
}

use super::MessageKind;

/// The schema text of `kind`, or `None` for types vinept only reads.
pub fn ros2msg(kind: MessageKind) -> Option<String> {
    Some(match kind {
        MessageKind::Image => compose(IMAGE, &[HEADER, TIME]),
        MessageKind::CompressedImage => compose(COMPRESSED_IMAGE, &[HEADER, TIME]),
        MessageKind::CameraInfo => compose(CAMERA_INFO, &[HEADER, TIME, ROI]),
        MessageKind::Imu => compose(IMU, &[HEADER, TIME, QUATERNION, VECTOR3]),
        MessageKind::NavSatFix => compose(NAV_SAT_FIX, &[HEADER, TIME, NAV_SAT_STATUS]),
        MessageKind::MagneticField => compose(MAGNETIC_FIELD, &[HEADER, TIME, VECTOR3]),
        MessageKind::Tf => compose(
            TF_MESSAGE,
            &[
                TRANSFORM_STAMPED,
                HEADER,
                TIME,
                TRANSFORM,
                VECTOR3,
                QUATERNION,
            ],
        ),
        MessageKind::Odometry => compose(
            ODOMETRY,
            &[
                HEADER,
                TIME,
                POSE_WITH_COVARIANCE,
                POSE,
                POINT,
                QUATERNION,
                TWIST_WITH_COVARIANCE,
                TWIST,
                VECTOR3,
            ],
        ),
        MessageKind::PoseStamped => return None,
    })
}
