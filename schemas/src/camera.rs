//! The camera model every crate shares: pinhole intrinsics (`/camera/calibration`) and rigid
//! transforms (`/tf`), one definition each.

/// Pinhole intrinsics of the aligned colour and depth images, pixels. Pixel `(u, v)` covers
/// `[u, u + 1) x [v, v + 1)`, so its centre is at `u + 0.5`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// A typical RealSense D435 colour camera at 640x480 (`../shared/notes/rig-facts.md`):
    /// the simulated rig's camera, and the frame checks run against before a trial is read.
    pub const D435_640X480: Intrinsics = Intrinsics {
        width: 640,
        height: 480,
        fx: 615.0,
        fy: 615.0,
        cx: 320.0,
        cy: 240.0,
    };
}

/// A rigid transform `parent_from_child`: rotation as a unit quaternion `[x, y, z, w]`,
/// translation in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Translation, metres.
    pub translation_m: [f64; 3],
    /// Rotation quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

/// One RGB-D frame, depth aligned to colour.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbdFrame {
    /// Capture time, nanoseconds on the rig clock.
    pub time_ns: u64,
    /// Frame counter from the camera (gaps mean dropped frames).
    pub sequence: u32,
    /// `rgb8`, row-major, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// Depth, millimetres, row-major, 0 = no reading.
    pub depth_mm: Vec<u16>,
}
