//! The ROS 2 messages a rosbag2 RGB-D recording holds, as serde structs decoded from CDR
//! with `cdr-encoding`: `sensor_msgs/msg/Image`, `CompressedImage` and `CameraInfo` (only the
//! fields scoring reads, in their wire order; a struct may stop before the message ends).

use serde::Deserialize;

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub(crate) struct Time {
    pub(crate) sec: i32,
    pub(crate) nanosec: u32,
}

impl Time {
    /// Nanoseconds (since the epoch, for a driver's stamps).
    pub(crate) fn ns(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct Header {
    pub(crate) stamp: Time,
    #[allow(dead_code)] // on the wire before the fields read after it
    pub(crate) frame_id: String,
}

/// The header alone (the first field of every stamped message).
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct Stamped {
    pub(crate) header: Header,
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct Image<'a> {
    #[allow(dead_code)] // read for its place on the wire
    pub(crate) header: Header,
    pub(crate) height: u32,
    pub(crate) width: u32,
    pub(crate) encoding: String,
    pub(crate) is_bigendian: u8,
    pub(crate) step: u32,
    #[serde(borrow)]
    pub(crate) data: &'a [u8],
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct CompressedImage<'a> {
    #[allow(dead_code)] // read for its place on the wire
    pub(crate) header: Header,
    pub(crate) format: String,
    #[serde(borrow)]
    pub(crate) data: &'a [u8],
}

/// `sensor_msgs/msg/CameraInfo` up to `k` (the intrinsics).
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct CameraInfo {
    #[allow(dead_code)] // read for its place on the wire
    pub(crate) header: Header,
    pub(crate) height: u32,
    pub(crate) width: u32,
    #[allow(dead_code)] // read for its place on the wire
    pub(crate) distortion_model: String,
    #[allow(dead_code)] // read for its place on the wire
    pub(crate) d: Vec<f64>,
    pub(crate) k: [f64; 9],
}

/// `sensor_msgs/msg/JointState` up to `position` (the joints' names and positions).
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct JointState {
    pub(crate) header: Header,
    pub(crate) name: Vec<String>,
    pub(crate) position: Vec<f64>,
}

/// Decodes a CDR payload (its 4-byte encapsulation header, then the message): plain CDR in
/// either byte order. XCDR2 and parameter lists (what a ROS 2 `sensor_msgs` message never
/// uses) are refused naming their representation.
pub(crate) fn decode<'a, T: Deserialize<'a>>(data: &'a [u8]) -> Result<T, String> {
    let Some((head, body)) = data.split_at_checked(4) else {
        return Err(format!(
            "{} bytes, fewer than the 4 of a CDR encapsulation header",
            data.len()
        ));
    };
    let decoded = match [head[0], head[1]] {
        [0, 0] => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        [0, 1] => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        other => {
            return Err(format!(
                "CDR representation {:02x}{:02x} is not plain CDR (0000 or 0001)",
                other[0], other[1]
            ));
        }
    };
    decoded
        .map(|(t, _)| t)
        .map_err(|e| format!("does not decode as CDR: {e}"))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    /// A little-endian CDR `sensor_msgs/Image` by hand, as the protocols note lays it out.
    fn image_bytes() -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend(1_700_000_000_i32.to_le_bytes());
        v.extend(250_u32.to_le_bytes());
        v.extend(4_u32.to_le_bytes());
        v.extend(b"cam\0");
        v.extend(2_u32.to_le_bytes()); // height
        v.extend(3_u32.to_le_bytes()); // width
        v.extend(5_u32.to_le_bytes());
        v.extend(b"rgb8\0");
        v.push(0); // is_bigendian
        v.extend([0, 0]); // step aligned to 4 (from the body's start)
        v.extend(9_u32.to_le_bytes()); // step
        v.extend(18_u32.to_le_bytes());
        v.extend(0..18u8);
        v
    }

    #[test]
    fn an_image_decodes_with_its_stamp_and_pixels() {
        let bytes = image_bytes();
        let img: Image = decode(&bytes).unwrap();
        assert_eq!(img.header.stamp.ns(), 1_700_000_000_000_000_250);
        assert_eq!((img.width, img.height, img.step), (3, 2, 9));
        assert_eq!(img.encoding, "rgb8");
        assert_eq!(img.data, (0..18u8).collect::<Vec<_>>().as_slice());
        let stamped: Stamped = decode(&bytes).unwrap();
        assert_eq!(stamped.header.stamp.ns(), img.header.stamp.ns());
        assert!(decode::<Image>(&bytes[..40]).is_err());
        let mut xcdr2 = bytes.clone();
        xcdr2[1] = 7;
        assert!(decode::<Image>(&xcdr2).unwrap_err().contains("0007"));
    }
}
