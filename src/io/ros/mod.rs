//! ROS messages: the types vinept reads ([`msgs`]), their wire formats ([`wire`]) and the one
//! registry from a schema name to its decoder. An unknown schema is not an error: its topic is
//! listed and its messages are skipped.

pub mod definitions;
pub mod msgs;
pub mod wire;

pub use wire::{Dialect, WireError};

macro_rules! registry {
    ($($kind:ident => $ty:ident, $ros:literal, [$($alias:literal),*];)+) => {
        /// A message type vinept decodes.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum MessageKind { $($kind),+ }

        /// A decoded message, borrowing its large fields from the payload. It serialises as
        /// its fields alone (for `--json` output and tests).
        #[derive(Clone, Debug, PartialEq, serde::Serialize)]
        #[serde(untagged)]
        pub enum Message<'a> { $($kind(msgs::$ty<'a>)),+ }

        impl MessageKind {
            /// The kind of a schema name in any of its spellings (`sensor_msgs/msg/Image`,
            /// `sensor_msgs/Image`); `None` when vinept does not read it.
            pub fn from_schema(name: &str) -> Option<MessageKind> {
                let name = name.trim();
                let ros1_style = name.replacen("/msg/", "/", 1);
                match ros1_style.as_str() {
                    $($ros $(| $alias)* => Some(MessageKind::$kind),)+
                    _ => None,
                }
            }

            /// The type's `package/Type` name, e.g. `sensor_msgs/Image`.
            pub fn type_name(self) -> &'static str {
                match self { $(MessageKind::$kind => $ros),+ }
            }

            /// Decodes a payload of this kind.
            pub fn decode(self, payload: &[u8], dialect: Dialect) -> Result<Message<'_>, WireError> {
                match self {
                    $(MessageKind::$kind => wire::from_payload::<msgs::$ty>(payload, dialect).map(Message::$kind)),+
                }
            }
        }
    };
}

registry! {
    Image => Image, "sensor_msgs/Image", [];
    CompressedImage => CompressedImage, "sensor_msgs/CompressedImage", [];
    CameraInfo => CameraInfo, "sensor_msgs/CameraInfo", [];
    Imu => Imu, "sensor_msgs/Imu", [];
    NavSatFix => NavSatFix, "sensor_msgs/NavSatFix", [];
    MagneticField => MagneticField, "sensor_msgs/MagneticField", [];
    Tf => TfMessage, "tf2_msgs/TFMessage", ["tf/tfMessage"];
    Odometry => Odometry, "nav_msgs/Odometry", [];
    PoseStamped => PoseStamped, "geometry_msgs/PoseStamped", [];
}

impl Message<'_> {
    /// The message's header, for all types but `TFMessage` (whose transforms each have one).
    pub fn header(&self) -> Option<&msgs::Header<'_>> {
        match self {
            Message::Image(m) => Some(&m.header),
            Message::CompressedImage(m) => Some(&m.header),
            Message::CameraInfo(m) => Some(&m.header),
            Message::Imu(m) => Some(&m.header),
            Message::NavSatFix(m) => Some(&m.header),
            Message::MagneticField(m) => Some(&m.header),
            Message::Odometry(m) => Some(&m.header),
            Message::PoseStamped(m) => Some(&m.header),
            Message::Tf(_) => None,
        }
    }
}
