//! Which topics of a ROS 2 bag (rosbag2, MCAP storage, CDR messages) hold the colour, the
//! aligned depth and the camera info: realsense-ros's names by default (with and without its
//! doubled `/camera/camera` namespace, raw or through image_transport's `compressed` and
//! `compressedDepth`), or the names given in the scoring config's `[input]` table.

use serde::{Deserialize, Serialize};

/// The scoring config's `[input]` table: topic names of a ROS 2 bag that does not use
/// realsense-ros's defaults. A name left out is searched among the defaults. softspin's own
/// trials (protobuf channels) ignore it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputTopics {
    /// Colour images (`sensor_msgs/msg/Image` `rgb8`/`bgr8`, or `CompressedImage` jpeg/png).
    pub color: Option<String>,
    /// Depth aligned to colour (`Image` `16UC1` mm or `32FC1` m, or `CompressedImage`
    /// `16UC1; compressedDepth png`).
    pub depth: Option<String>,
    /// The colour camera's `sensor_msgs/msg/CameraInfo` (its `K` gives the intrinsics).
    pub camera_info: Option<String>,
}

/// realsense-ros's colour topics, in the order they are looked for.
pub const DEFAULT_COLOR: [&str; 4] = [
    "/camera/camera/color/image_raw",
    "/camera/color/image_raw",
    "/camera/camera/color/image_raw/compressed",
    "/camera/color/image_raw/compressed",
];
/// realsense-ros's depth-aligned-to-colour topics (`align_depth.enable:=true`).
pub const DEFAULT_DEPTH: [&str; 4] = [
    "/camera/camera/aligned_depth_to_color/image_raw",
    "/camera/aligned_depth_to_color/image_raw",
    "/camera/camera/aligned_depth_to_color/image_raw/compressedDepth",
    "/camera/aligned_depth_to_color/image_raw/compressedDepth",
];
/// realsense-ros's colour camera info topics.
pub const DEFAULT_CAMERA_INFO: [&str; 4] = [
    "/camera/camera/color/camera_info",
    "/camera/color/camera_info",
    "/camera/camera/aligned_depth_to_color/camera_info",
    "/camera/aligned_depth_to_color/camera_info",
];

/// `sensor_msgs/msg/Image`'s schema name.
pub(crate) const IMAGE: &str = "sensor_msgs/msg/Image";
/// `sensor_msgs/msg/CompressedImage`'s schema name.
pub(crate) const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// `sensor_msgs/msg/CameraInfo`'s schema name.
pub(crate) const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";

/// One image topic of a bag and whether it is compressed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ImageTopic {
    pub(crate) name: String,
    pub(crate) compressed: bool,
}

/// The topics a bag's frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct BagTopics {
    pub(crate) color: ImageTopic,
    pub(crate) depth: ImageTopic,
    pub(crate) camera_info: String,
}

/// A channel as the file declares it: topic and schema name.
pub(crate) type Channel<'a> = (&'a str, &'a str);

impl InputTopics {
    /// Picks the colour, depth and camera info topics among `channels` (each topic's schema
    /// checked), or says what is missing, naming what was looked for.
    pub(crate) fn resolve(&self, channels: &[Channel<'_>]) -> Result<BagTopics, String> {
        let color = pick(
            channels,
            self.color.as_deref(),
            &DEFAULT_COLOR,
            "colour image",
            "color",
            &[IMAGE, COMPRESSED_IMAGE],
        )?;
        let depth = pick(
            channels,
            self.depth.as_deref(),
            &DEFAULT_DEPTH,
            "depth-aligned-to-colour image",
            "depth",
            &[IMAGE, COMPRESSED_IMAGE],
        )
        .map_err(|e| {
            match channels
                .iter()
                .find(|(t, _)| t.ends_with("/depth/image_rect_raw"))
            {
                // Depth in the depth camera's own frame does not line up with colour pixels.
                Some((t, _)) => format!(
                    "{e}; it has {t}, depth in the depth camera's frame: record with realsense-ros's align_depth.enable:=true"
                ),
                None => e,
            }
        })?;
        let camera_info = pick(
            channels,
            self.camera_info.as_deref(),
            &DEFAULT_CAMERA_INFO,
            "camera info",
            "camera_info",
            &[CAMERA_INFO],
        )?;
        Ok(BagTopics {
            color: ImageTopic {
                compressed: color.1 == COMPRESSED_IMAGE,
                name: color.0.to_string(),
            },
            depth: ImageTopic {
                compressed: depth.1 == COMPRESSED_IMAGE,
                name: depth.0.to_string(),
            },
            camera_info: camera_info.0.to_string(),
        })
    }
}

fn pick<'a>(
    channels: &[Channel<'a>],
    configured: Option<&str>,
    defaults: &[&str],
    what: &str,
    key: &str,
    schemas: &[&str],
) -> Result<Channel<'a>, String> {
    let found = match configured {
        Some(name) => channels.iter().find(|(t, _)| *t == name).ok_or_else(|| {
            format!("no {what} topic {name} (the scoring config's [input] {key})")
        })?,
        None => defaults
            .iter()
            .find_map(|d| channels.iter().find(|(t, _)| t == d))
            .ok_or_else(|| {
                format!(
                    "no {what} topic: none of {} (name it in the scoring config's [input] {key})",
                    defaults.join(", ")
                )
            })?,
    };
    if !schemas.contains(&found.1) {
        return Err(format!(
            "{} is {}, not {}",
            found.0,
            if found.1.is_empty() {
                "without a schema"
            } else {
                found.1
            },
            schemas.join(" or ")
        ));
    }
    Ok(*found)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    #[test]
    fn realsense_names_are_found_with_and_without_the_doubled_namespace() {
        let doubled = [
            ("/camera/camera/color/image_raw", IMAGE),
            ("/camera/camera/aligned_depth_to_color/image_raw", IMAGE),
            ("/camera/camera/color/camera_info", CAMERA_INFO),
        ];
        let t = InputTopics::default().resolve(&doubled).unwrap();
        assert_eq!(t.color.name, "/camera/camera/color/image_raw");
        assert!(!t.depth.compressed);
        let single = [
            ("/camera/color/image_raw/compressed", COMPRESSED_IMAGE),
            (
                "/camera/aligned_depth_to_color/image_raw/compressedDepth",
                COMPRESSED_IMAGE,
            ),
            ("/camera/color/camera_info", CAMERA_INFO),
        ];
        let t = InputTopics::default().resolve(&single).unwrap();
        assert!(t.color.compressed && t.depth.compressed);
        assert_eq!(t.camera_info, "/camera/color/camera_info");
    }

    #[test]
    fn what_is_missing_is_named_with_the_key_that_maps_it() {
        let no_info = [
            ("/rgb", IMAGE),
            ("/camera/camera/depth/image_rect_raw", IMAGE),
        ];
        let input = InputTopics {
            color: Some("/rgb".into()),
            ..Default::default()
        };
        let e = input.resolve(&no_info).unwrap_err();
        assert!(e.contains("align_depth.enable:=true"), "{e}");
        let with_depth = [("/rgb", IMAGE), ("/d", IMAGE)];
        let input = InputTopics {
            color: Some("/rgb".into()),
            depth: Some("/d".into()),
            camera_info: None,
        };
        let e = input.resolve(&with_depth).unwrap_err();
        assert!(
            e.contains("no camera info topic") && e.contains("[input] camera_info"),
            "{e}"
        );
        let wrong = [("/rgb", CAMERA_INFO)];
        let e = input.resolve(&wrong).unwrap_err();
        assert!(e.contains("/rgb is sensor_msgs/msg/CameraInfo"), "{e}");
    }
}
