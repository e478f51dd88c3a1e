//! A RealSense camera streaming through librealsense2's pipeline (loaded at run time, see
//! [`crate::camera::realsense`]): colour `rgb8` and depth `z16` at 640x480 and 30 fps, depth aligned to
//! colour by librealsense's own `align` block, the colour stream's intrinsics from the device,
//! the device's frame numbers and hardware timestamps, depth in millimetres by the depth
//! sensor's scale. The source is an attached camera (by serial), streaming throughout, or a
//! RealSense recording (`.bag`, `.db3`) that librealsense plays back as a device, from its
//! start at each trial ([`RealSenseCamera::restart`]), as the replay camera plays a trial.
//!
//! What is shown, and how: a recording made with Intel's SDK (its software device and
//! recorder, `tests/python/realsense_recording.py`) played through this code by Intel's own
//! library, frames checked against the ones recorded. No camera has been attached here: the
//! USB side of a real device is librealsense's, not this module's.
#![allow(unsafe_code)] // FFI to librealsense2's C API; every pointer is owned and freed below.

use std::ffi::{CString, c_int, c_uint, c_void};
use std::path::Path;

use softspin_recorder::rig::Intrinsics;

use crate::camera::realsense::{Err, RealSense, RealSenseError};

/// Frame size and rate asked of the camera when the rig file names none.
pub const WIDTH: u32 = 640;
/// Frame height, pixels.
pub const HEIGHT: u32 = 480;
/// Frames per second.
pub const FPS: u32 = 30;

/// The colour and depth streams asked of the camera (the rig file's `[camera] width`,
/// `height`, `fps`): both streams at this size and rate, depth aligned to colour. 848x480 is
/// librealsense's default depth mode for the D435; its colour stream has the mode too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamSettings {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

impl Default for StreamSettings {
    fn default() -> Self {
        StreamSettings {
            width: WIDTH,
            height: HEIGHT,
            fps: FPS,
        }
    }
}

/// How long opening waits for the first frameset (its intrinsics), ms.
pub const FIRST_FRAME_TIMEOUT_MS: u32 = 5000;

/// How a run waits for the camera's auto exposure to settle before any frame is kept
/// (the rig file's `[camera] settle_min_frames` and `settle_max_frames`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SettleSettings {
    /// Frames always dropped first (0: only as many as the exposure needs).
    pub min_frames: u32,
    /// The most frames dropped waiting (the bound on the wait: 30 is a second at 30 fps, what
    /// Intel's own examples drop); the frames after are kept whether or not it settled.
    pub max_frames: u32,
}

impl Default for SettleSettings {
    fn default() -> Self {
        SettleSettings {
            min_frames: 0,
            max_frames: 30,
        }
    }
}

/// Consecutive frames that must agree for the exposure to count as settled.
pub const STEADY_FRAMES: usize = 3;
/// How far the steady frames' exposure (or, without exposure metadata, mean brightness) may
/// differ from their mean, as a fraction of it.
pub const STEADY_TOLERANCE: f64 = 0.03;

/// What the last settling found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Settled {
    /// Frames dropped.
    pub dropped: u32,
    /// Whether it settled within the bound (false: the bound was reached first).
    pub steady: bool,
    /// The device's auto exposure setting as its frames report it (`None`: no metadata).
    pub auto_exposure: Option<bool>,
    /// The last dropped frame's exposure, microseconds, when the frames carry it.
    pub exposure_us: Option<i64>,
}

/// Whether `values` (the last [`STEADY_FRAMES`]) agree within [`STEADY_TOLERANCE`].
fn steady(values: &[f64]) -> bool {
    if values.len() < STEADY_FRAMES {
        return false;
    }
    let last = &values[values.len() - STEADY_FRAMES..];
    let mean = last.iter().sum::<f64>() / last.len() as f64;
    mean > 0.0
        && last
            .iter()
            .all(|v| (v - mean).abs() <= STEADY_TOLERANCE * mean)
}

/// A colour frame's mean brightness, 0..255.
fn mean_brightness(rgb: &[u8]) -> f64 {
    if rgb.is_empty() {
        return 0.0;
    }
    rgb.iter().map(|v| f64::from(*v)).sum::<f64>() / rgb.len() as f64
}

// rs_sensor.h / rs_frame.h / rs_types.h enum values (checked against pyrealsense2 2.59's).
const STREAM_DEPTH: c_int = 1;
const STREAM_COLOR: c_int = 2;
const FORMAT_Z16: c_int = 1;
const FORMAT_RGB8: c_int = 5;
const EXTENSION_DEPTH_SENSOR: c_int = 7;
// rs2_frame_metadata_value.
const METADATA_ACTUAL_EXPOSURE: c_int = 3;
const METADATA_AUTO_EXPOSURE: c_int = 5;

/// `rs2_intrinsics`.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy)]
struct Rs2Intrinsics {
    width: c_int,
    height: c_int,
    ppx: f32,
    ppy: f32,
    fx: f32,
    fy: f32,
    model: c_int,
    coeffs: [f32; 5],
}

type Ptr = *mut c_void;
type Create = unsafe extern "C" fn(*mut Err) -> Ptr;
type CreateContext = unsafe extern "C" fn(c_int, *mut Err) -> Ptr;
type Delete = unsafe extern "C" fn(Ptr);
type EnableStream = unsafe extern "C" fn(Ptr, c_int, c_int, c_int, c_int, c_int, c_int, *mut Err);
type EnableDevice = unsafe extern "C" fn(Ptr, *const std::ffi::c_char, *mut Err);
type EnableFile = unsafe extern "C" fn(Ptr, *const std::ffi::c_char, c_int, *mut Err);
type WithPtr = unsafe extern "C" fn(Ptr, *mut Err) -> Ptr;
type Start = unsafe extern "C" fn(Ptr, Ptr, *mut Err) -> Ptr;
type Stop = unsafe extern "C" fn(Ptr, *mut Err);
type WaitFrames = unsafe extern "C" fn(Ptr, c_uint, *mut Err) -> Ptr;
type PollFrames = unsafe extern "C" fn(Ptr, *mut Ptr, *mut Err) -> c_int;
type CreateAlign = unsafe extern "C" fn(c_int, *mut Err) -> Ptr;
type CreateQueue = unsafe extern "C" fn(c_int, *mut Err) -> Ptr;
type StartQueue = unsafe extern "C" fn(Ptr, Ptr, *mut Err);
type ProcessFrame = unsafe extern "C" fn(Ptr, Ptr, *mut Err);
type Count = unsafe extern "C" fn(Ptr, *mut Err) -> c_int;
type Extract = unsafe extern "C" fn(Ptr, c_int, *mut Err) -> Ptr;
type ProfileData =
    unsafe extern "C" fn(Ptr, *mut c_int, *mut c_int, *mut c_int, *mut c_int, *mut c_int, *mut Err);
type GetIntrinsics = unsafe extern "C" fn(Ptr, *mut Rs2Intrinsics, *mut Err);
type FrameData = unsafe extern "C" fn(Ptr, *mut Err) -> *const c_void;
type FrameNumber = unsafe extern "C" fn(Ptr, *mut Err) -> u64;
type Timestamp = unsafe extern "C" fn(Ptr, *mut Err) -> f64;
type Extendable = unsafe extern "C" fn(Ptr, c_int, *mut Err) -> c_int;
type DepthScale = unsafe extern "C" fn(Ptr, *mut Err) -> f32;
type CreateAt = unsafe extern "C" fn(Ptr, c_int, *mut Err) -> Ptr;
type Duration = unsafe extern "C" fn(Ptr, *mut Err) -> u64;
type SupportsMetadata = unsafe extern "C" fn(Ptr, c_int, *mut Err) -> c_int;
type GetMetadata = unsafe extern "C" fn(Ptr, c_int, *mut Err) -> i64;

/// The C functions the stream uses, resolved once.
#[derive(Clone, Copy)]
struct Api {
    delete_config: Delete,
    delete_pipeline: Delete,
    delete_profile: Delete,
    delete_block: Delete,
    delete_queue: Delete,
    delete_context: Delete,
    delete_device: Delete,
    delete_sensor: Delete,
    delete_sensor_list: Delete,
    release_frame: Delete,
    start: Start,
    stop: Stop,
    poll: PollFrames,
    wait: WaitFrames,
    process: ProcessFrame,
    wait_queue: WaitFrames,
    count: Count,
    extract: Extract,
    stream_profile: WithPtr,
    profile_data: ProfileData,
    intrinsics: GetIntrinsics,
    data: FrameData,
    size: Count,
    number: FrameNumber,
    timestamp: Timestamp,
    supports_metadata: SupportsMetadata,
    metadata: GetMetadata,
}

/// One aligned frameset.
#[derive(Debug, Clone)]
pub struct CapturedFrame {
    /// The colour frame's exposure, microseconds, when its metadata holds it.
    pub exposure_us: Option<i64>,
    /// The colour frame's auto-exposure flag, when its metadata holds it.
    pub auto_exposure: Option<bool>,
    /// The colour frame's number from the device (gaps are dropped frames).
    pub frame_number: u64,
    /// The colour frame's timestamp, milliseconds, in the device's clock domain.
    pub timestamp_ms: f64,
    /// `rgb8`, row-major.
    pub rgb: Vec<u8>,
    /// Depth aligned to colour, millimetres, 0 = no reading.
    pub depth_mm: Vec<u16>,
}

/// Where the frames come from.
#[derive(Debug, Clone, Copy)]
pub enum Source<'a> {
    /// An attached camera (empty serial: the only one).
    Device {
        /// Its serial number.
        serial: &'a str,
    },
    /// A RealSense recording played back as a device, from its start at each trial.
    Recording {
        /// The `.bag` or `.db3` file.
        file: &'a Path,
    },
}

/// A streaming RealSense pipeline.
pub struct RealSenseCamera {
    rs: RealSense,
    api: Api,
    context: Ptr,
    config: Ptr,
    pipeline: Ptr,
    profile: Ptr,
    align: Ptr,
    queue: Ptr,
    intrinsics: Intrinsics,
    fps: f64,
    depth_scale_m: f32,
    /// A recording's length, ns; `None` for a camera (it streams until stopped).
    recording_ns: Option<u64>,
    describe: String,
    settle: SettleSettings,
    settled: Settled,
}

impl std::fmt::Debug for RealSenseCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RealSenseCamera")
            .field("source", &self.describe)
            .finish_non_exhaustive()
    }
}

/// A resource freed on every path unless kept.
struct Owned {
    ptr: Ptr,
    delete: Delete,
}

impl Owned {
    fn new(ptr: Ptr, delete: Delete) -> Owned {
        Owned { ptr, delete }
    }
    fn keep(mut self) -> Ptr {
        std::mem::replace(&mut self.ptr, std::ptr::null_mut())
    }
}

impl Drop for Owned {
    fn drop(&mut self) {
        if !self.ptr.is_null() {
            // SAFETY: `ptr` came from the matching create call and is deleted once.
            unsafe { (self.delete)(self.ptr) };
        }
    }
}

fn call_err(call: &'static str, message: &str) -> RealSenseError {
    RealSenseError::Call {
        call,
        message: message.to_owned(),
    }
}

impl RealSenseCamera {
    /// Starts colour and depth streams at 640x480 and 30 fps from `source` and waits for the
    /// first frameset (for the colour stream's intrinsics).
    pub fn open(rs: RealSense, source: Source<'_>) -> Result<RealSenseCamera, RealSenseError> {
        Self::open_with(rs, source, StreamSettings::default())
    }

    /// [`RealSenseCamera::open`] with the streams at `stream`'s size and rate; the
    /// intrinsics and the depth scale are the device's own for that mode.
    pub fn open_with(
        rs: RealSense,
        source: Source<'_>,
        stream: StreamSettings,
    ) -> Result<RealSenseCamera, RealSenseError> {
        let api = Api {
            delete_config: rs.symbol("rs2_delete_config\0")?,
            delete_pipeline: rs.symbol("rs2_delete_pipeline\0")?,
            delete_profile: rs.symbol("rs2_delete_pipeline_profile\0")?,
            delete_block: rs.symbol("rs2_delete_processing_block\0")?,
            delete_queue: rs.symbol("rs2_delete_frame_queue\0")?,
            delete_context: rs.symbol("rs2_delete_context\0")?,
            delete_device: rs.symbol("rs2_delete_device\0")?,
            delete_sensor: rs.symbol("rs2_delete_sensor\0")?,
            delete_sensor_list: rs.symbol("rs2_delete_sensor_list\0")?,
            release_frame: rs.symbol("rs2_release_frame\0")?,
            start: rs.symbol("rs2_pipeline_start_with_config\0")?,
            stop: rs.symbol("rs2_pipeline_stop\0")?,
            poll: rs.symbol("rs2_pipeline_poll_for_frames\0")?,
            wait: rs.symbol("rs2_pipeline_wait_for_frames\0")?,
            process: rs.symbol("rs2_process_frame\0")?,
            wait_queue: rs.symbol("rs2_wait_for_frame\0")?,
            count: rs.symbol("rs2_embedded_frames_count\0")?,
            extract: rs.symbol("rs2_extract_frame\0")?,
            stream_profile: rs.symbol("rs2_get_frame_stream_profile\0")?,
            profile_data: rs.symbol("rs2_get_stream_profile_data\0")?,
            intrinsics: rs.symbol("rs2_get_video_stream_intrinsics\0")?,
            data: rs.symbol("rs2_get_frame_data\0")?,
            size: rs.symbol("rs2_get_frame_data_size\0")?,
            number: rs.symbol("rs2_get_frame_number\0")?,
            timestamp: rs.symbol("rs2_get_frame_timestamp\0")?,
            supports_metadata: rs.symbol("rs2_supports_frame_metadata\0")?,
            metadata: rs.symbol("rs2_get_frame_metadata\0")?,
        };
        let api_version: unsafe extern "C" fn(*mut Err) -> c_int =
            rs.symbol("rs2_get_api_version\0")?;
        let create_context: CreateContext = rs.symbol("rs2_create_context\0")?;
        let create_config: Create = rs.symbol("rs2_create_config\0")?;
        let enable_stream: EnableStream = rs.symbol("rs2_config_enable_stream\0")?;
        let enable_device: EnableDevice = rs.symbol("rs2_config_enable_device\0")?;
        let enable_file: EnableFile =
            rs.symbol("rs2_config_enable_device_from_file_repeat_option\0")?;
        let create_pipeline: WithPtr = rs.symbol("rs2_create_pipeline\0")?;
        let start: Start = rs.symbol("rs2_pipeline_start_with_config\0")?;
        let create_align: CreateAlign = rs.symbol("rs2_create_align\0")?;
        let create_queue: CreateQueue = rs.symbol("rs2_create_frame_queue\0")?;
        let start_queue: StartQueue = rs.symbol("rs2_start_processing_queue\0")?;
        let profile_device: WithPtr = rs.symbol("rs2_pipeline_profile_get_device\0")?;
        let query_sensors: WithPtr = rs.symbol("rs2_query_sensors\0")?;
        let sensors_count: Count = rs.symbol("rs2_get_sensors_count\0")?;
        let create_sensor: CreateAt = rs.symbol("rs2_create_sensor\0")?;
        let extendable: Extendable = rs.symbol("rs2_is_sensor_extendable_to\0")?;
        let depth_scale: DepthScale = rs.symbol("rs2_get_depth_scale\0")?;
        let playback_duration: Duration = rs.symbol("rs2_playback_get_duration\0")?;

        let describe = match source {
            Source::Device { serial: "" } => "the RealSense camera".to_owned(),
            Source::Device { serial } => format!("the RealSense camera {serial}"),
            Source::Recording { file } => format!("the RealSense recording {}", file.display()),
        };
        let mut error: Err = std::ptr::null_mut();
        // SAFETY (this block): every prototype is the header's; each handle is owned by an
        // `Owned` (freed on every early return) until kept in the camera, whose `Drop` frees it.
        unsafe {
            let version = api_version(&mut error);
            rs.check("rs2_get_api_version", error)?;
            let context = Owned::new(create_context(version, &mut error), api.delete_context);
            rs.check("rs2_create_context", error)?;
            let config = Owned::new(create_config(&mut error), api.delete_config);
            rs.check("rs2_create_config", error)?;
            for (kind, format) in [(STREAM_COLOR, FORMAT_RGB8), (STREAM_DEPTH, FORMAT_Z16)] {
                enable_stream(
                    config.ptr,
                    kind,
                    0,
                    stream.width as c_int,
                    stream.height as c_int,
                    format,
                    stream.fps as c_int,
                    &mut error,
                );
                rs.check("rs2_config_enable_stream", error)?;
            }
            match source {
                Source::Device { serial } if !serial.is_empty() => {
                    let s = CString::new(serial)
                        .map_err(|_| call_err("rs2_config_enable_device", "serial holds NUL"))?;
                    enable_device(config.ptr, s.as_ptr(), &mut error);
                    rs.check("rs2_config_enable_device", error)?;
                }
                Source::Device { .. } => {}
                Source::Recording { file } => {
                    let f = CString::new(file.as_os_str().as_encoded_bytes()).map_err(|_| {
                        call_err("rs2_config_enable_device_from_file", "path holds NUL")
                    })?;
                    enable_file(config.ptr, f.as_ptr(), 0, &mut error);
                    rs.check("rs2_config_enable_device_from_file", error)?;
                }
            }
            let pipeline = Owned::new(
                create_pipeline(context.ptr, &mut error),
                api.delete_pipeline,
            );
            rs.check("rs2_create_pipeline", error)?;
            let profile = Owned::new(
                start(pipeline.ptr, config.ptr, &mut error),
                api.delete_profile,
            );
            rs.check("rs2_pipeline_start_with_config", error)?;
            // From here the pipeline runs: stop it on an early return.
            let stop_on_error = StopGuard {
                stop: api.stop,
                pipeline: pipeline.ptr,
                armed: true,
            };
            // The depth sensor's scale (metres per unit; D400: 0.001 by default).
            let mut scale = 0.001f32;
            let device = Owned::new(profile_device(profile.ptr, &mut error), api.delete_device);
            rs.check("rs2_pipeline_profile_get_device", error)?;
            let recording_ns = match source {
                Source::Recording { .. } => {
                    let d = playback_duration(device.ptr, &mut error);
                    rs.check("rs2_playback_get_duration", error)?;
                    Some(d)
                }
                Source::Device { .. } => None,
            };
            let sensors = Owned::new(
                query_sensors(device.ptr, &mut error),
                api.delete_sensor_list,
            );
            rs.check("rs2_query_sensors", error)?;
            let n = sensors_count(sensors.ptr, &mut error);
            rs.check("rs2_get_sensors_count", error)?;
            for i in 0..n.max(0) {
                let sensor =
                    Owned::new(create_sensor(sensors.ptr, i, &mut error), api.delete_sensor);
                rs.check("rs2_create_sensor", error)?;
                let is_depth = extendable(sensor.ptr, EXTENSION_DEPTH_SENSOR, &mut error);
                rs.check("rs2_is_sensor_extendable_to", error)?;
                if is_depth != 0 {
                    let s = depth_scale(sensor.ptr, &mut error);
                    rs.check("rs2_get_depth_scale", error)?;
                    if s.is_finite() && s > 0.0 {
                        scale = s;
                    }
                }
            }
            let align = Owned::new(create_align(STREAM_COLOR, &mut error), api.delete_block);
            rs.check("rs2_create_align", error)?;
            let queue = Owned::new(create_queue(2, &mut error), api.delete_queue);
            rs.check("rs2_create_frame_queue", error)?;
            start_queue(align.ptr, queue.ptr, &mut error);
            rs.check("rs2_start_processing_queue", error)?;
            let mut camera = RealSenseCamera {
                rs,
                api,
                context: std::ptr::null_mut(),
                config: std::ptr::null_mut(),
                pipeline: std::ptr::null_mut(),
                profile: std::ptr::null_mut(),
                align: std::ptr::null_mut(),
                queue: std::ptr::null_mut(),
                intrinsics: Intrinsics {
                    width: stream.width,
                    height: stream.height,
                    fx: 0.0,
                    fy: 0.0,
                    cx: 0.0,
                    cy: 0.0,
                },
                fps: f64::from(stream.fps),
                depth_scale_m: scale,
                recording_ns,
                describe,
                settle: SettleSettings::default(),
                settled: Settled::default(),
            };
            let first = (api.wait)(pipeline.ptr, FIRST_FRAME_TIMEOUT_MS, &mut error);
            camera.rs.check("rs2_pipeline_wait_for_frames", error)?;
            let first = camera.align_frameset(first, queue.ptr, align.ptr, true)?;
            if first.is_none() {
                return Err(call_err(
                    "rs2_pipeline_wait_for_frames",
                    "the first frameset has no colour and depth frame",
                ));
            }
            let mut stop_on_error = stop_on_error;
            stop_on_error.armed = false;
            camera.context = context.keep();
            camera.config = config.keep();
            camera.pipeline = pipeline.keep();
            camera.profile = profile.keep();
            camera.align = align.keep();
            camera.queue = queue.keep();
            Ok(camera)
        }
    }

    /// Sets how frames are dropped while the exposure settles and settles now: before a
    /// run's first trial, frames are dropped until the colour frames' exposure metadata (or,
    /// without it, their mean brightness) holds steady over [`STEADY_FRAMES`] frames, at least
    /// `min_frames` and at most `max_frames` of them.
    pub fn settle_with(&mut self, settle: SettleSettings) -> Result<Settled, RealSenseError> {
        self.settle = settle;
        self.settle_now()
    }

    /// What the last settling found (dropped frames, exposure).
    pub fn settled(&self) -> Settled {
        self.settled
    }

    /// Drops frames until the exposure is steady (see [`RealSenseCamera::settle_with`]).
    fn settle_now(&mut self) -> Result<Settled, RealSenseError> {
        let mut found = Settled::default();
        let mut values: Vec<f64> = Vec::new();
        while found.dropped < self.settle.max_frames {
            let mut error: Err = std::ptr::null_mut();
            // SAFETY: the pipeline is running; the frameset received is owned and handed to
            // the align block, which releases it.
            let frameset =
                unsafe { (self.api.wait)(self.pipeline, FIRST_FRAME_TIMEOUT_MS, &mut error) };
            self.rs.check("rs2_pipeline_wait_for_frames", error)?;
            // SAFETY: as above.
            let Some(f) =
                (unsafe { self.align_frameset(frameset, self.queue, self.align, false)? })
            else {
                continue;
            };
            found.dropped += 1;
            found.auto_exposure = f.auto_exposure;
            found.exposure_us = f.exposure_us;
            values.push(match f.exposure_us {
                Some(us) => us as f64,
                None => mean_brightness(&f.rgb),
            });
            if found.dropped >= self.settle.min_frames && steady(&values) {
                found.steady = true;
                break;
            }
        }
        self.settled = found;
        Ok(found)
    }

    /// What it streams from, for messages.
    pub fn describe(&self) -> &str {
        &self.describe
    }

    /// The colour stream's intrinsics (depth is aligned to it).
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// The depth sensor's scale as the device gives it, metres per unit (D400: 0.001 by
    /// default; a D405: 0.0001).
    pub fn depth_scale_m(&self) -> f32 {
        self.depth_scale_m
    }

    /// The stream's frame rate.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// The framesets ready now, aligned, oldest first.
    pub fn poll(&mut self) -> Result<Vec<CapturedFrame>, RealSenseError> {
        let mut out = Vec::new();
        loop {
            let mut frame: Ptr = std::ptr::null_mut();
            let mut error: Err = std::ptr::null_mut();
            // SAFETY: the pipeline is running; `frame` receives an owned frameset.
            let got = unsafe { (self.api.poll)(self.pipeline, &mut frame, &mut error) };
            self.rs.check("rs2_pipeline_poll_for_frames", error)?;
            if got == 0 || frame.is_null() {
                return Ok(out);
            }
            // SAFETY: `frame` is owned here and handed to the align block.
            if let Some(f) = unsafe { self.align_frameset(frame, self.queue, self.align, false)? } {
                out.push(f);
            }
        }
    }

    /// Drops the framesets waiting (a new trial starts from the next one).
    pub fn flush(&mut self) -> Result<(), RealSenseError> {
        self.poll().map(|_| ())
    }

    /// Before a trial: a camera's waiting framesets are dropped; a recording is played again
    /// from its start (the pipeline restarted), so every trial gets the whole of it.
    pub fn restart(&mut self) -> Result<(), RealSenseError> {
        if self.recording_ns.is_none() {
            return self.flush();
        }
        let mut error: Err = std::ptr::null_mut();
        // SAFETY: the pipeline, its profile and the config are this camera's; the old
        // profile is deleted once and replaced by the new one.
        unsafe {
            (self.api.stop)(self.pipeline, &mut error);
            self.rs.check("rs2_pipeline_stop", error)?;
            (self.api.delete_profile)(self.profile);
            self.profile = std::ptr::null_mut();
            let profile = (self.api.start)(self.pipeline, self.config, &mut error);
            self.rs.check("rs2_pipeline_start_with_config", error)?;
            self.profile = profile;
        }
        // A replayed recording starts dark again: its exposure settles again.
        self.settle_now()?;
        Ok(())
    }

    /// Whether frames are still to come `since_start_ns` after the trial's start: always for
    /// a camera; for a recording, until its end.
    pub fn streaming_at(&self, since_start_ns: u64) -> bool {
        // A recording's frames dropped while its exposure settled are played before the
        // trial starts: its end comes that much sooner.
        let settled_ns = (f64::from(self.settled.dropped) * 1e9 / self.fps.max(1.0)) as u64;
        self.recording_ns
            .is_none_or(|d| since_start_ns.saturating_add(settled_ns) < d)
    }

    /// Aligns an owned frameset and copies its colour and depth; with `read_intrinsics`,
    /// the colour profile's intrinsics and rate become the camera's.
    ///
    /// # Safety
    /// `frameset` is an owned `rs2_frame*`; `queue` and `align` are this camera's.
    unsafe fn align_frameset(
        &mut self,
        frameset: Ptr,
        queue: Ptr,
        align: Ptr,
        read_intrinsics: bool,
    ) -> Result<Option<CapturedFrame>, RealSenseError> {
        let api = self.api;
        let mut error: Err = std::ptr::null_mut();
        // SAFETY: as the function's contract; each frame extracted is released once.
        unsafe {
            (api.process)(align, frameset, &mut error);
            self.rs.check("rs2_process_frame", error)?;
            let aligned = Owned::new((api.wait_queue)(queue, 1000, &mut error), api.release_frame);
            self.rs.check("rs2_wait_for_frame", error)?;
            let n = (api.count)(aligned.ptr, &mut error);
            self.rs.check("rs2_embedded_frames_count", error)?;
            let mut rgb: Option<(Vec<u8>, u64, f64)> = None;
            let (mut exposure_us, mut auto_exposure) = (None, None);
            let mut depth: Option<Vec<u16>> = None;
            for i in 0..n.max(0) {
                let f = Owned::new((api.extract)(aligned.ptr, i, &mut error), api.release_frame);
                self.rs.check("rs2_extract_frame", error)?;
                let profile = (api.stream_profile)(f.ptr, &mut error);
                self.rs.check("rs2_get_frame_stream_profile", error)?;
                let (mut stream, mut format, mut index, mut uid, mut rate) = (0, 0, 0, 0, 0);
                (api.profile_data)(
                    profile,
                    &mut stream,
                    &mut format,
                    &mut index,
                    &mut uid,
                    &mut rate,
                    &mut error,
                );
                self.rs.check("rs2_get_stream_profile_data", error)?;
                let size = (api.size)(f.ptr, &mut error);
                self.rs.check("rs2_get_frame_data_size", error)?;
                let data = (api.data)(f.ptr, &mut error);
                self.rs.check("rs2_get_frame_data", error)?;
                let pixels = (self.intrinsics.width * self.intrinsics.height) as usize;
                if data.is_null() || size < 0 {
                    continue;
                }
                let bytes = std::slice::from_raw_parts(data.cast::<u8>(), size as usize);
                match (stream, format) {
                    (STREAM_COLOR, FORMAT_RGB8) if bytes.len() == pixels * 3 => {
                        let number = (api.number)(f.ptr, &mut error);
                        self.rs.check("rs2_get_frame_number", error)?;
                        let ts = (api.timestamp)(f.ptr, &mut error);
                        self.rs.check("rs2_get_frame_timestamp", error)?;
                        let mut read = |kind: c_int| -> Result<Option<i64>, RealSenseError> {
                            let supported = (api.supports_metadata)(f.ptr, kind, &mut error);
                            self.rs.check("rs2_supports_frame_metadata", error)?;
                            if supported == 0 {
                                return Ok(None);
                            }
                            let v = (api.metadata)(f.ptr, kind, &mut error);
                            self.rs.check("rs2_get_frame_metadata", error)?;
                            Ok(Some(v))
                        };
                        exposure_us = read(METADATA_ACTUAL_EXPOSURE)?;
                        auto_exposure = read(METADATA_AUTO_EXPOSURE)?.map(|v| v != 0);
                        if read_intrinsics {
                            let mut k = Rs2Intrinsics::default();
                            (api.intrinsics)(profile, &mut k, &mut error);
                            self.rs.check("rs2_get_video_stream_intrinsics", error)?;
                            self.intrinsics = Intrinsics {
                                width: u32::try_from(k.width).unwrap_or(self.intrinsics.width),
                                height: u32::try_from(k.height).unwrap_or(self.intrinsics.height),
                                fx: f64::from(k.fx),
                                fy: f64::from(k.fy),
                                cx: f64::from(k.ppx),
                                cy: f64::from(k.ppy),
                            };
                            if rate > 0 {
                                self.fps = f64::from(rate);
                            }
                        }
                        rgb = Some((bytes.to_vec(), number, ts));
                    }
                    (STREAM_DEPTH, FORMAT_Z16) if bytes.len() == pixels * 2 => {
                        let to_mm = self.depth_scale_m * 1000.0;
                        let exact = (to_mm - 1.0).abs() < 1e-6;
                        depth = Some(
                            bytes
                                .chunks_exact(2)
                                .map(|b| {
                                    let raw = u16::from_le_bytes([b[0], b[1]]);
                                    if exact {
                                        raw
                                    } else {
                                        (f32::from(raw) * to_mm).round().min(65535.0) as u16
                                    }
                                })
                                .collect(),
                        );
                    }
                    _ => {}
                }
            }
            Ok(match (rgb, depth) {
                (Some((rgb, frame_number, timestamp_ms)), Some(depth_mm)) => Some(CapturedFrame {
                    exposure_us,
                    auto_exposure,
                    frame_number,
                    timestamp_ms,
                    rgb,
                    depth_mm,
                }),
                _ => None,
            })
        }
    }
}

/// Stops a started pipeline on an early return from [`RealSenseCamera::open`].
struct StopGuard {
    stop: Stop,
    pipeline: Ptr,
    armed: bool,
}

impl Drop for StopGuard {
    fn drop(&mut self) {
        if self.armed {
            let mut error: Err = std::ptr::null_mut();
            // SAFETY: the pipeline was started and is still alive (its `Owned` drops later,
            // being declared earlier). An error here is left: the pipeline is deleted next.
            unsafe { (self.stop)(self.pipeline, &mut error) };
        }
    }
}

impl Drop for RealSenseCamera {
    fn drop(&mut self) {
        let mut error: Err = std::ptr::null_mut();
        // SAFETY: each handle is this camera's, freed once; the pipeline stops first.
        unsafe {
            if !self.pipeline.is_null() {
                (self.api.stop)(self.pipeline, &mut error);
                let _ = self.rs.check("rs2_pipeline_stop", error);
            }
            for (ptr, delete) in [
                (self.align, self.api.delete_block),
                (self.queue, self.api.delete_queue),
                (self.profile, self.api.delete_profile),
                (self.pipeline, self.api.delete_pipeline),
                (self.config, self.api.delete_config),
                (self.context, self.api.delete_context),
            ] {
                if !ptr.is_null() {
                    delete(ptr);
                }
            }
        }
    }
}
