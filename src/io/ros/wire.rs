//! A serde deserializer for the two ROS wire formats, written here because no CDR crate borrows:
//! `cdr-encoding` visits a byte sequence one `u8` at a time with a lifetime not tied to the
//! input, and `cdr` reads from `io::Read`. Images are megabytes, so `&'de [u8]` and `&'de str`
//! fields here point into the recording itself.
//!
//! - **CDR** (ROS 2, XCDR1 plain): a 4-byte encapsulation header (`00 01` little-endian, `00 00`
//!   big-endian, then two option bytes); primitives aligned to their size relative to the end of
//!   that header; strings are a `u32` length that counts a trailing NUL.
//! - **ROS1**: little-endian, packed (no alignment), strings without NUL, and every
//!   `std_msgs/Header` starts with a `u32 seq`, which this deserializer skips whenever serde asks
//!   for a struct named `Header`, so one set of message structs serves both formats.

use serde::de::{self, DeserializeSeed, Visitor};
use serde::Deserialize;

/// Which ROS serialisation a payload uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dialect {
    /// ROS 2 CDR with its encapsulation header at the start of the payload.
    Cdr,
    /// ROS1 message serialisation.
    Ros1,
}

/// Why a payload could not be decoded, with the byte offset into it where that was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message} (at byte {offset} of {len})")]
pub struct WireError {
    pub message: String,
    pub offset: usize,
    pub len: usize,
}

impl de::Error for WireError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        WireError {
            message: msg.to_string(),
            offset: 0,
            len: 0,
        }
    }
}

/// Decodes one message of type `T` from `payload`.
pub fn from_payload<'de, T: Deserialize<'de>>(
    payload: &'de [u8],
    dialect: Dialect,
) -> Result<T, WireError> {
    let mut de = WireDeserializer::new(payload, dialect)?;
    T::deserialize(&mut de).map_err(|mut e| {
        // serde-generated errors (`custom`) do not know where they happened.
        if e.len == 0 {
            e.offset = de.pos;
            e.len = payload.len();
        }
        e
    })
}

pub struct WireDeserializer<'de> {
    input: &'de [u8],
    pos: usize,
    /// Where CDR alignment is counted from (just after the encapsulation header).
    origin: usize,
    big_endian: bool,
    dialect: Dialect,
}

impl<'de> WireDeserializer<'de> {
    pub fn new(input: &'de [u8], dialect: Dialect) -> Result<Self, WireError> {
        let mut de = WireDeserializer {
            input,
            pos: 0,
            origin: 0,
            big_endian: false,
            dialect,
        };
        if dialect == Dialect::Cdr {
            let header = de.take(4, "CDR encapsulation header")?;
            de.big_endian = match (header[0], header[1]) {
                (0x00, 0x00) => true,
                (0x00, 0x01) => false,
                (a, b) => {
                    return Err(de.error_at(
                        0,
                        format!(
                            "unsupported CDR encapsulation {a:#04x} {b:#04x} (plain CDR expected)"
                        ),
                    ))
                }
            };
            de.origin = 4;
        }
        Ok(de)
    }

    fn error_at(&self, offset: usize, message: String) -> WireError {
        WireError {
            message,
            offset,
            len: self.input.len(),
        }
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'de [u8], WireError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.input.len());
        match end {
            Some(end) => {
                let bytes = &self.input[self.pos..end];
                self.pos = end;
                Ok(bytes)
            }
            None => Err(self.error_at(
                self.pos,
                format!(
                    "message too short: {what} needs {n} bytes, {} left",
                    self.input.len() - self.pos
                ),
            )),
        }
    }

    fn align(&mut self, size: usize) -> Result<(), WireError> {
        if self.dialect == Dialect::Cdr {
            let misalign = (self.pos - self.origin) % size;
            if misalign != 0 {
                self.take(size - misalign, "alignment padding")?;
            }
        }
        Ok(())
    }

    fn fixed<const N: usize>(&mut self, what: &str) -> Result<[u8; N], WireError> {
        self.align(N)?;
        let mut bytes: [u8; N] = self
            .take(N, what)?
            .try_into()
            .expect("take returned N bytes");
        if self.big_endian {
            bytes.reverse();
        }
        Ok(bytes)
    }

    fn length(&mut self, what: &str) -> Result<usize, WireError> {
        let n = u32::from_le_bytes(self.fixed::<4>(what)?) as usize;
        // A corrupt length must not make us reserve gigabytes: no element is smaller than a byte.
        if n > self.input.len() - self.pos {
            return Err(self.error_at(
                self.pos,
                format!(
                    "{what} of {n} exceeds the {} bytes left",
                    self.input.len() - self.pos
                ),
            ));
        }
        Ok(n)
    }

    fn string(&mut self) -> Result<&'de str, WireError> {
        let start = self.pos;
        let n = self.length("string length")?;
        let mut bytes = self.take(n, "string")?;
        if self.dialect == Dialect::Cdr {
            // The length counts the NUL terminator; tolerate writers that omit it for "".
            if let Some((&0, rest)) = bytes.split_last() {
                bytes = rest;
            }
        }
        std::str::from_utf8(bytes)
            .map_err(|e| self.error_at(start, format!("string is not UTF-8: {e}")))
    }

    fn unsupported(&self, what: &str) -> WireError {
        self.error_at(self.pos, format!("{what} has no ROS wire representation"))
    }
}

macro_rules! primitive {
    ($method:ident, $visit:ident, $ty:ty) => {
        fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
            let bytes = self.fixed::<{ std::mem::size_of::<$ty>() }>(stringify!($ty))?;
            visitor.$visit(<$ty>::from_le_bytes(bytes))
        }
    };
}

impl<'de> de::Deserializer<'de> for &mut WireDeserializer<'de> {
    type Error = WireError;

    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, WireError> {
        Err(self.unsupported("a self-describing value"))
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        match self.take(1, "bool")?[0] {
            0 => visitor.visit_bool(false),
            1 => visitor.visit_bool(true),
            b => Err(self.error_at(self.pos - 1, format!("bool byte is {b}"))),
        }
    }

    fn deserialize_i8<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        visitor.visit_i8(self.take(1, "i8")?[0] as i8)
    }

    fn deserialize_u8<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        visitor.visit_u8(self.take(1, "u8")?[0])
    }

    primitive!(deserialize_i16, visit_i16, i16);
    primitive!(deserialize_u16, visit_u16, u16);
    primitive!(deserialize_i32, visit_i32, i32);
    primitive!(deserialize_u32, visit_u32, u32);
    primitive!(deserialize_i64, visit_i64, i64);
    primitive!(deserialize_u64, visit_u64, u64);
    primitive!(deserialize_f32, visit_f32, f32);
    primitive!(deserialize_f64, visit_f64, f64);

    fn deserialize_char<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        // ROS `char` is an 8-bit unsigned value.
        visitor.visit_char(self.take(1, "char")?[0] as char)
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        visitor.visit_borrowed_str(self.string()?)
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        visitor.visit_borrowed_str(self.string()?)
    }

    /// `uint8[]` fields (image data) are borrowed whole from the payload.
    fn deserialize_bytes<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        let n = self.length("byte array length")?;
        visitor.visit_borrowed_bytes(self.take(n, "byte array")?)
    }

    fn deserialize_byte_buf<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        self.deserialize_bytes(visitor)
    }

    fn deserialize_option<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, WireError> {
        Err(self.unsupported("an optional field"))
    }

    fn deserialize_unit<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        visitor.visit_unit()
    }

    fn deserialize_unit_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, WireError> {
        visitor.visit_unit()
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, WireError> {
        visitor.visit_newtype_struct(self)
    }

    /// Variable-length arrays: a `u32` count, then the elements.
    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, WireError> {
        let n = self.length("array length")?;
        visitor.visit_seq(Elements { de: self, left: n })
    }

    /// Fixed-length arrays (`float64[9]`): the elements only.
    fn deserialize_tuple<V: Visitor<'de>>(
        self,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, WireError> {
        visitor.visit_seq(Elements {
            de: self,
            left: len,
        })
    }

    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, WireError> {
        self.deserialize_tuple(len, visitor)
    }

    fn deserialize_map<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, WireError> {
        Err(self.unsupported("a map"))
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, WireError> {
        if name == "Header" && self.dialect == Dialect::Ros1 {
            self.take(4, "ROS1 header seq")?;
        }
        visitor.visit_seq(Elements {
            de: self,
            left: fields.len(),
        })
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        _visitor: V,
    ) -> Result<V::Value, WireError> {
        Err(self.unsupported("an enum"))
    }

    fn deserialize_identifier<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, WireError> {
        Err(self.unsupported("an identifier"))
    }

    fn deserialize_ignored_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, WireError> {
        Err(self.unsupported("an ignored value"))
    }

    fn is_human_readable(&self) -> bool {
        false
    }
}

struct Elements<'a, 'de> {
    de: &'a mut WireDeserializer<'de>,
    left: usize,
}

impl<'de> de::SeqAccess<'de> for Elements<'_, 'de> {
    type Error = WireError;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, WireError> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.left)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Deserialize)]
    struct Header<'a> {
        stamp: (i32, u32),
        frame_id: &'a str,
    }

    #[derive(Debug, PartialEq, Deserialize)]
    struct Sample<'a> {
        #[serde(borrow)]
        header: Header<'a>,
        flag: u8,
        value: f64,
        fixed: [u16; 2],
        data: &'a [u8],
    }

    /// The CDR bytes of `Sample`, laid out by hand: stamp at 0, frame_id length at 8 and its
    /// three bytes + NUL at 12, flag at 16, value aligned to 24, fixed at 32, data length at 36.
    fn cdr(big_endian: bool) -> Vec<u8> {
        let mut b: Vec<u8> = vec![0x00, if big_endian { 0x00 } else { 0x01 }, 0, 0];
        let put = |b: &mut Vec<u8>, bytes: &[u8]| {
            let mut v = bytes.to_vec();
            if big_endian {
                v.reverse();
            }
            b.extend(v);
        };
        put(&mut b, &(-5i32).to_le_bytes());
        put(&mut b, &7u32.to_le_bytes());
        put(&mut b, &4u32.to_le_bytes());
        b.extend(b"cam\0");
        b.push(1);
        b.extend([0xAA; 7]); // padding to the f64
        put(&mut b, &2.5f64.to_le_bytes());
        put(&mut b, &513u16.to_le_bytes());
        put(&mut b, &2u16.to_le_bytes());
        put(&mut b, &3u32.to_le_bytes());
        b.extend([9, 8, 7]);
        b
    }

    fn expected(payload: &[u8]) -> Sample<'_> {
        let data_start = payload.len() - 3;
        Sample {
            header: Header {
                stamp: (-5, 7),
                frame_id: "cam",
            },
            flag: 1,
            value: 2.5,
            fixed: [513, 2],
            data: &payload[data_start..],
        }
    }

    #[test]
    fn cdr_little_and_big_endian_decode_the_same_values() {
        for big in [false, true] {
            let bytes = cdr(big);
            let sample: Sample = from_payload(&bytes, Dialect::Cdr).unwrap();
            assert_eq!(sample, expected(&bytes), "big endian: {big}");
            // The byte array points into the payload: nothing was copied.
            assert_eq!(sample.data.as_ptr(), bytes[bytes.len() - 3..].as_ptr());
        }
    }

    #[test]
    fn ros1_skips_header_seq_and_packs_fields() {
        let mut b = Vec::new();
        b.extend(99u32.to_le_bytes()); // seq
        b.extend((-5i32).to_le_bytes());
        b.extend(7u32.to_le_bytes());
        b.extend(3u32.to_le_bytes());
        b.extend(b"cam");
        b.push(1);
        b.extend(2.5f64.to_le_bytes());
        b.extend(513u16.to_le_bytes());
        b.extend(2u16.to_le_bytes());
        b.extend(3u32.to_le_bytes());
        b.extend([9, 8, 7]);
        let sample: Sample = from_payload(&b, Dialect::Ros1).unwrap();
        assert_eq!(sample, expected(&b));
    }

    #[test]
    fn short_and_corrupt_payloads_are_errors_with_offsets() {
        let bytes = cdr(false);
        for cut in [0, 3, 4, 10, 17, 30, bytes.len() - 1] {
            let err = from_payload::<Sample>(&bytes[..cut], Dialect::Cdr).unwrap_err();
            assert!(
                err.message.contains("too short") || err.message.contains("exceeds"),
                "cut {cut}: {err}"
            );
            assert_eq!(err.len, cut);
        }
        let mut huge = bytes.clone();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        let err = from_payload::<Sample>(&huge, Dialect::Cdr).unwrap_err();
        assert!(err.message.contains("exceeds") && err.offset == 16, "{err}");
        let mut bad = bytes.clone();
        bad[1] = 0x07;
        assert!(from_payload::<Sample>(&bad, Dialect::Cdr)
            .unwrap_err()
            .message
            .contains("encapsulation"));
    }
}

/// CDR (little-endian) serialisation of the same message structs, for writing campaigns: the
/// inverse of [`from_payload`] with [`Dialect::Cdr`].
pub fn to_cdr<T: serde::Serialize>(value: &T) -> Result<Vec<u8>, WireError> {
    let mut out = CdrWriter {
        out: vec![0x00, 0x01, 0x00, 0x00],
    };
    value.serialize(&mut out)?;
    Ok(out.out)
}

impl serde::ser::Error for WireError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        WireError {
            message: msg.to_string(),
            offset: 0,
            len: 0,
        }
    }
}

struct CdrWriter {
    out: Vec<u8>,
}

impl CdrWriter {
    fn align(&mut self, size: usize) {
        while (self.out.len() - 4) % size != 0 {
            self.out.push(0);
        }
    }
    fn put<const N: usize>(&mut self, bytes: [u8; N]) {
        self.align(N);
        self.out.extend(bytes);
    }
    fn length(&mut self, n: usize) -> Result<(), WireError> {
        let n = u32::try_from(n).map_err(|_| {
            <WireError as serde::ser::Error>::custom("sequence longer than 2³² elements")
        })?;
        self.put(n.to_le_bytes());
        Ok(())
    }
    fn unsupported(what: &str) -> WireError {
        <WireError as serde::ser::Error>::custom(format!("{what} has no ROS wire representation"))
    }
}

macro_rules! put_primitive {
    ($method:ident, $ty:ty) => {
        fn $method(self, v: $ty) -> Result<(), WireError> {
            self.put(v.to_le_bytes());
            Ok(())
        }
    };
}

impl<'a> serde::Serializer for &'a mut CdrWriter {
    type Ok = ();
    type Error = WireError;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = serde::ser::Impossible<(), WireError>;
    type SerializeMap = serde::ser::Impossible<(), WireError>;
    type SerializeStruct = Self;
    type SerializeStructVariant = serde::ser::Impossible<(), WireError>;

    fn serialize_bool(self, v: bool) -> Result<(), WireError> {
        self.out.push(u8::from(v));
        Ok(())
    }
    fn serialize_i8(self, v: i8) -> Result<(), WireError> {
        self.out.push(v as u8);
        Ok(())
    }
    fn serialize_u8(self, v: u8) -> Result<(), WireError> {
        self.out.push(v);
        Ok(())
    }
    put_primitive!(serialize_i16, i16);
    put_primitive!(serialize_u16, u16);
    put_primitive!(serialize_i32, i32);
    put_primitive!(serialize_u32, u32);
    put_primitive!(serialize_i64, i64);
    put_primitive!(serialize_u64, u64);
    put_primitive!(serialize_f32, f32);
    put_primitive!(serialize_f64, f64);
    fn serialize_char(self, v: char) -> Result<(), WireError> {
        u8::try_from(v)
            .map(|b| self.out.push(b))
            .map_err(|_| CdrWriter::unsupported("a non-ASCII char"))
    }
    fn serialize_str(self, v: &str) -> Result<(), WireError> {
        self.length(v.len() + 1)?;
        self.out.extend(v.as_bytes());
        self.out.push(0);
        Ok(())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<(), WireError> {
        self.length(v.len())?;
        self.out.extend(v);
        Ok(())
    }
    fn serialize_none(self) -> Result<(), WireError> {
        Err(CdrWriter::unsupported("an optional field"))
    }
    fn serialize_some<T: ?Sized + serde::Serialize>(self, _: &T) -> Result<(), WireError> {
        Err(CdrWriter::unsupported("an optional field"))
    }
    fn serialize_unit(self) -> Result<(), WireError> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), WireError> {
        Ok(())
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
    ) -> Result<(), WireError> {
        Err(CdrWriter::unsupported("an enum"))
    }
    fn serialize_newtype_struct<T: ?Sized + serde::Serialize>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<(), WireError> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + serde::Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<(), WireError> {
        Err(CdrWriter::unsupported("an enum"))
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<Self, WireError> {
        self.length(len.ok_or_else(|| CdrWriter::unsupported("a sequence of unknown length"))?)?;
        Ok(self)
    }
    fn serialize_tuple(self, _: usize) -> Result<Self, WireError> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, WireError> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, WireError> {
        Err(CdrWriter::unsupported("an enum"))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, WireError> {
        Err(CdrWriter::unsupported("a map"))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, WireError> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, WireError> {
        Err(CdrWriter::unsupported("an enum"))
    }
    fn is_human_readable(&self) -> bool {
        false
    }
}

macro_rules! compound {
    ($trait:ident, $method:ident $(, $key:ident)?) => {
        impl serde::ser::$trait for &mut CdrWriter {
            type Ok = ();
            type Error = WireError;
            fn $method<T: ?Sized + serde::Serialize>(&mut self, $($key: &'static str,)? value: &T) -> Result<(), WireError> {
                $(let _ = $key;)?
                value.serialize(&mut **self)
            }
            fn end(self) -> Result<(), WireError> {
                Ok(())
            }
        }
    };
}

compound!(SerializeSeq, serialize_element);
compound!(SerializeTuple, serialize_element);
compound!(SerializeTupleStruct, serialize_field);
compound!(SerializeStruct, serialize_field, key);

#[cfg(test)]
mod writer_tests {
    use super::*;
    use crate::io::ros::MessageKind;

    /// Every fixture message, decoded from what rosbags wrote and re-encoded by `to_cdr`, gives
    /// back rosbags' bytes exactly (modulo trailing padding): the writer is the reader's inverse.
    #[test]
    fn to_cdr_reproduces_rosbags_bytes() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rosbag2_sqlite");
        let mut campaign = crate::io::Campaign::open(&path).unwrap();
        let mut n = 0;
        campaign
            .read(None, |m| {
                let kind = MessageKind::from_schema(&m.channel.schema).unwrap();
                let message = kind.decode(m.data, Dialect::Cdr).unwrap();
                let bytes = match &message {
                    crate::io::ros::Message::Image(x) => to_cdr(x),
                    crate::io::ros::Message::CompressedImage(x) => to_cdr(x),
                    crate::io::ros::Message::CameraInfo(x) => to_cdr(x),
                    crate::io::ros::Message::Imu(x) => to_cdr(x),
                    crate::io::ros::Message::NavSatFix(x) => to_cdr(x),
                    crate::io::ros::Message::MagneticField(x) => to_cdr(x),
                    crate::io::ros::Message::Tf(x) => to_cdr(x),
                    crate::io::ros::Message::Odometry(x) => to_cdr(x),
                    crate::io::ros::Message::PoseStamped(x) => to_cdr(x),
                }
                .unwrap();
                let theirs = m.data;
                assert!(
                    theirs.starts_with(&bytes) && theirs[bytes.len()..].iter().all(|&b| b == 0),
                    "{}: {} vs {} bytes",
                    m.channel.topic,
                    bytes.len(),
                    theirs.len()
                );
                n += 1;
                std::ops::ControlFlow::Continue(())
            })
            .unwrap();
        assert_eq!(n, 21);
    }
}
