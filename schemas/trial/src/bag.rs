//! ROS 2 bags (rosbag2, MCAP storage, CDR messages) read as trials: the camera info's `K` is
//! the calibration, and colour and aligned depth frames are paired by header stamp (each
//! colour frame with the nearest depth frame within half a frame period, one to one); frames
//! left unpaired are counted. The file is verified as a softspin trial is (chunks, CRCs,
//! summary counts); a bag has no softspin metadata.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use softspin_schemas::camera::Intrinsics;

use crate::error::{Damage, ReadError};
use crate::file::{RawMessage, read_indexed};
use crate::frames::{DamagePolicy, Frame, FrameScan};
use crate::image_decode::{self, Size};
use crate::input::{BagTopics, ImageTopic, InputTopics};
use crate::ros2_msgs::{self, CameraInfo, CompressedImage, Image, Stamped};
use crate::scan;
use crate::summary::{ChannelInfo, Summary};

/// A file whose channels carry CDR messages is a ROS 2 bag.
pub(crate) fn is_ros2(channels: &BTreeMap<u16, ChannelInfo>) -> bool {
    channels.values().any(|c| c.message_encoding == "cdr")
}

/// What opening a bag found.
pub(crate) struct OpenedBag {
    pub(crate) topics: BagTopics,
    pub(crate) calibration: Intrinsics,
    /// Damage a linear read found (only when reading what survived).
    pub(crate) damage: Option<Damage>,
}

fn bad(path: &Path, topic: &str, problem: impl Into<String>) -> ReadError {
    ReadError::BadMessage {
        path: path.into(),
        topic: topic.into(),
        problem: problem.into(),
    }
}

/// Picks the bag's topics and reads its first camera info.
pub(crate) fn open(
    path: &Path,
    bytes: &[u8],
    summary: Option<&Summary>,
    channels: &BTreeMap<u16, ChannelInfo>,
    input: &InputTopics,
    policy: DamagePolicy,
) -> Result<OpenedBag, ReadError> {
    let listed: Vec<(&str, &str)> = channels
        .values()
        .map(|c| (c.topic.as_str(), c.schema.as_str()))
        .collect();
    let topics = input
        .resolve(&listed)
        .map_err(|missing| ReadError::NotATrial {
            path: path.into(),
            missing,
        })?;
    let info_topic = topics.camera_info.as_str();
    let mut info: Option<Result<Intrinsics, ReadError>> = None;
    let mut take = |m: RawMessage<'_>| -> Result<(), ReadError> {
        if info.is_none() {
            info = Some(intrinsics(path, info_topic, m.data));
        }
        Ok(())
    };
    let len = bytes.len() as u64;
    let damage = match summary.map(|s| {
        read_indexed(
            path,
            &mut Cursor::new(bytes),
            len,
            s,
            Some(&[info_topic]),
            &mut take,
        )
    }) {
        Some(Ok(())) => None,
        Some(Err(e)) if policy == DamagePolicy::Refuse || e.damage().is_none() => return Err(e),
        _ => {
            let scanned = scan::scan(path, bytes, None, Some(&[info_topic]), false, &mut take)?;
            match scanned.damage.into_iter().next() {
                Some(d) if policy == DamagePolicy::Refuse => {
                    return Err(ReadError::Damaged {
                        path: path.into(),
                        damage: Box::new(d),
                    });
                }
                d => d,
            }
        }
    };
    let calibration = match info {
        Some(k) => k?,
        None => {
            return Err(match damage {
                Some(damage) => ReadError::Damaged {
                    path: path.into(),
                    damage: Box::new(damage),
                },
                None => ReadError::NotATrial {
                    path: path.into(),
                    missing: format!("no camera info: {info_topic} has no messages"),
                },
            });
        }
    };
    Ok(OpenedBag {
        topics,
        calibration,
        damage,
    })
}

/// The intrinsics of a `sensor_msgs/msg/CameraInfo`.
fn intrinsics(path: &Path, topic: &str, data: &[u8]) -> Result<Intrinsics, ReadError> {
    let c: CameraInfo = ros2_msgs::decode(data).map_err(|e| bad(path, topic, e))?;
    let k = c.k;
    if c.width == 0 || c.height == 0 || !(k[0] > 0.0 && k[4] > 0.0) {
        return Err(bad(
            path,
            topic,
            format!(
                "camera info of a {}x{} image with fx {} and fy {}: no intrinsics",
                c.width, c.height, k[0], k[4]
            ),
        ));
    }
    Ok(Intrinsics {
        width: c.width,
        height: c.height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
    })
}

/// An opened bag, as [`crate::Trial`] holds it.
pub(crate) struct Opened<'a> {
    pub(crate) path: &'a Path,
    pub(crate) bytes: &'a [u8],
    pub(crate) summary: Option<&'a Summary>,
    pub(crate) policy: DamagePolicy,
    pub(crate) opened_damage: Option<&'a Damage>,
    pub(crate) calibration: &'a Intrinsics,
    pub(crate) topics: &'a BagTopics,
}

/// Each colour frame's depth partner: `pairs[i] = (colour index, depth index)`, in colour
/// order; the frame period the tolerance came from.
struct Pairing {
    pairs: Vec<(usize, usize)>,
    period_ns: i64,
}

/// The median spacing of sorted stamps (a frame period), if there are two.
fn median_period(stamps: &[i64]) -> Option<i64> {
    let mut sorted = stamps.to_vec();
    sorted.sort_unstable();
    let mut gaps: Vec<i64> = sorted
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|g| *g > 0)
        .collect();
    gaps.sort_unstable();
    gaps.get(gaps.len() / 2).copied()
}

/// Pairs each colour stamp with the nearest depth stamp within half a frame period, one to
/// one (a depth frame two colour frames want goes to the nearer).
fn pair(color: &[i64], depth: &[i64]) -> Pairing {
    // 30 fps when a stream has a single frame.
    let period_ns = median_period(color)
        .or_else(|| median_period(depth))
        .unwrap_or(33_333_333);
    let tolerance = period_ns / 2;
    let mut by_stamp: Vec<(i64, usize)> = depth.iter().copied().zip(0..).collect();
    by_stamp.sort_unstable();
    // Best colour frame for each depth frame: (distance, colour index).
    let mut claimed: BTreeMap<usize, (i64, usize)> = BTreeMap::new();
    for (ci, &tc) in color.iter().enumerate() {
        let at = by_stamp.partition_point(|(t, _)| *t < tc);
        let nearest = [at.checked_sub(1), Some(at)]
            .into_iter()
            .flatten()
            .filter_map(|i| by_stamp.get(i))
            .map(|&(td, di)| ((td - tc).abs(), di))
            .min();
        if let Some((dist, di)) = nearest
            && dist <= tolerance
            && claimed.get(&di).is_none_or(|&(d, _)| dist < d)
        {
            claimed.insert(di, (dist, ci));
        }
    }
    let mut pairs: Vec<(usize, usize)> =
        claimed.into_iter().map(|(di, (_, ci))| (ci, di)).collect();
    pairs.sort_unstable();
    Pairing { pairs, period_ns }
}

/// The nearest colour and depth stamps, for the error when none pair.
fn nearest_gap(color: &[i64], depth: &[i64]) -> Option<i64> {
    let mut sorted = depth.to_vec();
    sorted.sort_unstable();
    color
        .iter()
        .filter_map(|&tc| {
            let at = sorted.partition_point(|t| *t < tc);
            [at.checked_sub(1), Some(at)]
                .into_iter()
                .flatten()
                .filter_map(|i| sorted.get(i))
                .map(|td| (td - tc).abs())
                .min()
        })
        .min()
}

fn color_pixels(
    path: &Path,
    topic: &ImageTopic,
    data: &[u8],
    size: Size,
) -> Result<Vec<u8>, ReadError> {
    let name = topic.name.as_str();
    if topic.compressed {
        let img: CompressedImage = ros2_msgs::decode(data).map_err(|e| bad(path, name, e))?;
        return image_decode::compressed_rgb(&img.format, img.data, size)
            .map_err(|e| bad(path, name, e));
    }
    let img: Image = ros2_msgs::decode(data).map_err(|e| bad(path, name, e))?;
    image_decode::check_size("the image", (img.width, img.height), size)
        .map_err(|e| bad(path, name, e))?;
    image_decode::raw_rgb(&img.encoding, img.step, img.data, size).map_err(|e| bad(path, name, e))
}

fn depth_pixels(
    path: &Path,
    topic: &ImageTopic,
    data: &[u8],
    size: Size,
) -> Result<Vec<u16>, ReadError> {
    let name = topic.name.as_str();
    if topic.compressed {
        let img: CompressedImage = ros2_msgs::decode(data).map_err(|e| bad(path, name, e))?;
        return image_decode::compressed_depth(&img.format, img.data, size)
            .map_err(|e| bad(path, name, e));
    }
    let img: Image = ros2_msgs::decode(data).map_err(|e| bad(path, name, e))?;
    image_decode::check_size("the image", (img.width, img.height), size)
        .map_err(|e| bad(path, name, e))?;
    image_decode::raw_depth(
        &img.encoding,
        img.is_bigendian != 0,
        img.step,
        img.data,
        size,
    )
    .map_err(|e| bad(path, name, e))
}

/// A frame waiting for its partner.
#[derive(Default)]
struct Pending {
    time_ns: Option<u64>,
    rgb: Option<Vec<u8>>,
    depth_mm: Option<Vec<u16>>,
}

/// Streams a bag's paired frames in colour order (time from the first paired colour stamp),
/// verifying the file as [`crate::Trial::for_each_frame`] does.
pub(crate) fn for_each_frame<E: From<ReadError>>(
    bag: &Opened<'_>,
    on_frame: &mut dyn FnMut(Frame) -> Result<(), E>,
) -> Result<FrameScan, E> {
    let path = bag.path;
    let (color_topic, depth_topic) = (&bag.topics.color, &bag.topics.depth);
    let wanted = [color_topic.name.as_str(), depth_topic.name.as_str()];
    let known = bag.summary.map(|s| &s.channels);
    // First pass: the stamps.
    let mut color_stamps = Vec::new();
    let mut depth_stamps = Vec::new();
    let scanned = scan::scan(path, bag.bytes, known, Some(&wanted), false, &mut |m| {
        let s: Stamped = ros2_msgs::decode(m.data).map_err(|e| bad(path, m.topic, e))?;
        if m.topic == color_topic.name {
            color_stamps.push(s.header.stamp.ns());
        } else {
            depth_stamps.push(s.header.stamp.ns());
        }
        Ok::<(), ReadError>(())
    })?;
    let mut damage = bag
        .opened_damage
        .cloned()
        .or_else(|| scanned.damage.first().cloned());
    if damage.is_none()
        && let Some(s) = bag.summary
    {
        damage = scan::against_summary(&scanned, s).into_iter().next();
    }
    let damaged = |damage: Damage| -> E {
        ReadError::Damaged {
            path: path.into(),
            damage: Box::new(damage),
        }
        .into()
    };
    if let Some(d) = &damage
        && bag.policy == DamagePolicy::Refuse
    {
        return Err(damaged(d.clone()));
    }
    for (stamps, topic) in [(&color_stamps, color_topic), (&depth_stamps, depth_topic)] {
        if stamps.is_empty() {
            return Err(match damage {
                Some(d) => damaged(d),
                None => ReadError::NotATrial {
                    path: path.into(),
                    missing: format!("{} has no messages", topic.name),
                }
                .into(),
            });
        }
    }
    let pairing = pair(&color_stamps, &depth_stamps);
    if pairing.pairs.is_empty() {
        let gap = nearest_gap(&color_stamps, &depth_stamps).unwrap_or(i64::MAX);
        return Err(ReadError::NoMatchingStamps {
            path: path.into(),
            color: color_stamps.len() as u64,
            depth: depth_stamps.len() as u64,
            detail: format!(
                "the nearest are {:.1} ms apart, more than half a frame ({:.1} ms)",
                gap as f64 * 1e-6,
                pairing.period_ns as f64 * 0.5e-6
            ),
        }
        .into());
    }
    let t0 = pairing
        .pairs
        .iter()
        .map(|&(ci, _)| color_stamps[ci])
        .min()
        .unwrap_or(0);
    // Pair number of each colour and depth message.
    let mut of_color: BTreeMap<usize, usize> = BTreeMap::new();
    let mut of_depth: BTreeMap<usize, usize> = BTreeMap::new();
    for (k, &(ci, di)) in pairing.pairs.iter().enumerate() {
        of_color.insert(ci, k);
        of_depth.insert(di, k);
    }
    // Second pass: decode the paired frames and hand them on in colour order.
    let size = (bag.calibration.width, bag.calibration.height);
    let (mut ci, mut di) = (0_usize, 0_usize);
    let mut pending: BTreeMap<usize, Pending> = BTreeMap::new();
    let mut next = 0_usize;
    let mut yielded = 0_u32;
    scan::scan(
        path,
        bag.bytes,
        known,
        Some(&wanted),
        false,
        &mut |m| -> Result<(), E> {
            if m.topic == color_topic.name {
                let i = ci;
                ci += 1;
                if let Some(&k) = of_color.get(&i) {
                    let p = pending.entry(k).or_default();
                    p.rgb = Some(color_pixels(path, color_topic, m.data, size)?);
                    p.time_ns = Some(color_stamps[i].saturating_sub(t0).max(0) as u64);
                }
            } else {
                let i = di;
                di += 1;
                if let Some(&k) = of_depth.get(&i) {
                    pending.entry(k).or_default().depth_mm =
                        Some(depth_pixels(path, depth_topic, m.data, size)?);
                }
            }
            while let Some(p) = pending.get(&next)
                && p.rgb.is_some()
                && p.depth_mm.is_some()
            {
                let Some(Pending {
                    time_ns: Some(time_ns),
                    rgb: Some(rgb),
                    depth_mm: Some(depth_mm),
                }) = pending.remove(&next)
                else {
                    break;
                };
                on_frame(Frame {
                    index: yielded,
                    time_ns,
                    rgb,
                    depth_mm,
                })?;
                yielded += 1;
                next += 1;
            }
            Ok(())
        },
    )?;
    let paired = pairing.pairs.len() as u32;
    Ok(FrameScan {
        frames: yielded,
        damage,
        unpaired_color: color_stamps.len() as u32 - paired,
        unpaired_depth: depth_stamps.len() as u32 - paired,
        time_origin_ns: Some(t0),
    })
}

/// One `sensor_msgs/msg/JointState` message of a bag: its header stamp (nanoseconds since
/// the epoch) and each joint's name and position (radians or metres, as the bag has them).
#[derive(Debug, Clone, PartialEq)]
pub struct JointStates {
    /// Header stamp, nanoseconds since the epoch.
    pub stamp_ns: i64,
    /// Joint names, in the message's order.
    pub names: Vec<String>,
    /// Positions, one per name.
    pub positions: Vec<f64>,
}

/// Every `sensor_msgs/msg/JointState` message on `topic` of the bag at `path`, in file order;
/// an empty list when the bag has no such topic. A message that does not decode, or has
/// another number of positions than names, is an error naming the file and the topic.
pub fn read_joint_states(path: &Path, topic: &str) -> Result<Vec<JointStates>, ReadError> {
    let mut file = crate::file::TrialFile::open(path)?;
    let mut out = Vec::new();
    file.for_each_message(Some(&[topic]), &mut |m| {
        let bad = |problem: String| ReadError::BadMessage {
            path: path.into(),
            topic: topic.to_string(),
            problem,
        };
        if m.schema != JOINT_STATE {
            return Err(bad(format!("schema {}, expected {JOINT_STATE}", m.schema)));
        }
        let js: ros2_msgs::JointState = ros2_msgs::decode(m.data).map_err(&bad)?;
        if js.position.len() != js.name.len() {
            return Err(bad(format!(
                "{} positions for {} joint names",
                js.position.len(),
                js.name.len()
            )));
        }
        out.push(JointStates {
            stamp_ns: js.header.stamp.ns(),
            names: js.name,
            positions: js.position,
        });
        Ok(())
    })?;
    Ok(out)
}

/// `sensor_msgs/msg/JointState`'s schema name.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    const MS: i64 = 1_000_000;

    #[test]
    fn frames_pair_with_the_nearest_stamp_within_half_a_frame_one_to_one() {
        // 30 fps colour; depth 5 ms late, one depth frame missing, one 20 ms off.
        let color: Vec<i64> = (0..6).map(|i| 1_000 * MS + i * 33 * MS).collect();
        let depth = vec![
            color[0] + 5 * MS,
            color[1] + 5 * MS,
            color[3] + 20 * MS,
            color[4] - 2 * MS,
            color[5] + 5 * MS,
        ];
        let p = pair(&color, &depth);
        assert_eq!(p.period_ns, 33 * MS);
        assert_eq!(p.pairs, vec![(0, 0), (1, 1), (4, 3), (5, 4)]);
        // Two colour frames near one depth frame: the nearer keeps it.
        let p = pair(&[5 * MS, 10 * MS, 33 * MS], &[12 * MS]);
        assert_eq!(p.pairs, vec![(1, 0)]);
        // Stamps a second apart: nothing pairs.
        let far: Vec<i64> = color.iter().map(|t| t + 1_000 * MS).collect();
        assert!(pair(&color, &far).pairs.is_empty());
        assert_eq!(nearest_gap(&color, &far), Some(835 * MS));
    }
}
