//! librealsense2, loaded at run time (it is not in Debian, so the build must not need it):
//! the library from the rig file's `[camera] library` or the loader's path, its API version,
//! and the cameras attached (name, serial, firmware), through its C API (`rs2_*`).
//!
//! What is shown: loading Intel's library (the `rs2_*` C API as the `pyrealsense2` wheel
//! exports it), reading its version and finding no camera on a machine without one. The
//! streaming itself is [`crate::camera::realsense_stream`].
#![allow(unsafe_code)] // FFI to librealsense2's C API; every call is wrapped below.

use std::ffi::{CStr, c_char, c_int, c_void};
use std::path::{Path, PathBuf};

use crate::doctor::arm_camera::DeviceReport;

/// The names tried on the loader's path when the rig file names no library: the development
/// link, then the runtime package's versioned names (Intel's packages ship `.so.2.MINOR`).
pub fn default_names() -> Vec<String> {
    let mut names = vec!["librealsense2.so".to_owned()];
    names.extend(
        (50..=70)
            .rev()
            .map(|minor| format!("librealsense2.so.2.{minor}")),
    );
    names
}

/// Why librealsense2 cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RealSenseError {
    /// No library could be loaded.
    #[error(
        "librealsense2 could not be loaded (tried {tried}; last: {last}). librealsense2 is not \
         packaged in Debian: install Intel's librealsense2 packages (their apt repository, see \
         https://github.com/IntelRealSense/librealsense/blob/master/doc/distribution_linux.md) \
         or build it from source, and name the library with [camera] library = \
         \"/path/to/librealsense2.so\" if it is not on the loader's path"
    )]
    Missing {
        /// What was tried.
        tried: String,
        /// The loader's last message.
        last: String,
    },
    /// The library lacks a function of the C API.
    #[error("{}: not librealsense2: it has no {symbol} ({message})", library.display())]
    Symbol {
        /// The library loaded.
        library: PathBuf,
        /// The function.
        symbol: &'static str,
        /// The loader's message.
        message: String,
    },
    /// A C API call reported an error.
    #[error("librealsense2 {call}: {message}")]
    Call {
        /// The function.
        call: &'static str,
        /// `rs2_get_error_message`.
        message: String,
    },
}

/// An `rs2_error*` out-parameter.
pub(crate) type Err = *mut c_void;
type GetApiVersion = unsafe extern "C" fn(*mut Err) -> c_int;
type CreateContext = unsafe extern "C" fn(c_int, *mut Err) -> *mut c_void;
type DeleteHandle = unsafe extern "C" fn(*mut c_void);
type QueryDevices = unsafe extern "C" fn(*const c_void, *mut Err) -> *mut c_void;
type DeviceCount = unsafe extern "C" fn(*const c_void, *mut Err) -> c_int;
type CreateDevice = unsafe extern "C" fn(*const c_void, c_int, *mut Err) -> *mut c_void;
type SupportsInfo = unsafe extern "C" fn(*const c_void, c_int, *mut Err) -> c_int;
type GetInfo = unsafe extern "C" fn(*const c_void, c_int, *mut Err) -> *const c_char;
type ErrorMessage = unsafe extern "C" fn(*const c_void) -> *const c_char;
type FreeError = unsafe extern "C" fn(*mut c_void);

/// `RS2_CAMERA_INFO_NAME`, `_SERIAL_NUMBER`, `_FIRMWARE_VERSION` (rs_sensor.h).
const INFO_NAME: c_int = 0;
const INFO_SERIAL: c_int = 1;
const INFO_FIRMWARE: c_int = 2;

/// One camera attached.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealSenseDevice {
    /// e.g. "Intel RealSense D435".
    pub name: String,
    /// Serial number.
    pub serial: String,
    /// Firmware version.
    pub firmware: String,
}

/// The RealSense models the doctor tells apart by the device's name: their depth ranges and
/// depth units differ (a D405 sees close up, in units of 0.1 mm), which the scoring's box and
/// threshold must be calibrated to (`softspin calibrate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RealSenseModel {
    /// D405: short range (about 7 to 50 cm), no projector, depth unit 0.1 mm.
    D405,
    /// D415: rolling-shutter stereo, narrow field of view, depth unit 1 mm.
    D415,
    /// D435 or D435i: global-shutter stereo, wide field of view, depth unit 1 mm.
    D435,
    /// D455: long baseline, depth unit 1 mm.
    D455,
    /// Another device (a recording's software device, a model not listed).
    Other,
}

impl RealSenseModel {
    /// The model a device's name (`RS2_CAMERA_INFO_NAME`, e.g. "Intel RealSense D435I")
    /// names.
    pub fn from_name(name: &str) -> RealSenseModel {
        let upper = name.to_ascii_uppercase();
        let has = |m: &str| {
            upper.split(|c: char| !c.is_ascii_alphanumeric()).any(|w| {
                w.strip_prefix(m).is_some_and(|rest| {
                    rest.is_empty() || rest.chars().all(|c| c.is_ascii_alphabetic())
                })
            })
        };
        if has("D405") {
            RealSenseModel::D405
        } else if has("D415") {
            RealSenseModel::D415
        } else if has("D435") {
            RealSenseModel::D435
        } else if has("D455") {
            RealSenseModel::D455
        } else {
            RealSenseModel::Other
        }
    }

    /// What it means for the rig, one line.
    pub fn describe(self) -> &'static str {
        match self {
            RealSenseModel::D405 => {
                "a D405 (close range, about 7 to 50 cm; depth unit 0.1 mm, read from the \
                 device): run `softspin calibrate` on its trials"
            }
            RealSenseModel::D415 => {
                "a D415 (narrow view, rolling shutter; depth unit 1 mm): run `softspin \
                 calibrate` on its trials"
            }
            RealSenseModel::D435 => "a D435 (wide view, global-shutter depth; depth unit 1 mm)",
            RealSenseModel::D455 => "a D455 (long range; depth unit 1 mm)",
            RealSenseModel::Other => {
                "not a model softspin knows: its intrinsics and depth scale are read from it"
            }
        }
    }
}

/// librealsense2, loaded.
pub struct RealSense {
    library: libloading::Library,
    path: PathBuf,
}

impl std::fmt::Debug for RealSense {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RealSense")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl RealSense {
    /// Loads `library`, or the first of [`default_names`] the loader finds.
    pub fn load(library: Option<&Path>) -> Result<RealSense, RealSenseError> {
        let names: Vec<PathBuf> = match library {
            Some(l) => vec![l.to_path_buf()],
            None => default_names().into_iter().map(PathBuf::from).collect(),
        };
        let mut last = String::new();
        for name in &names {
            // SAFETY: loading runs the library's initialisers; librealsense2's are those of
            // any C++ library (static objects), run once.
            match unsafe { libloading::Library::new(name) } {
                Ok(library) => {
                    let rs = RealSense {
                        library,
                        path: name.clone(),
                    };
                    // A library without the API is refused now, not at the first call.
                    rs.symbol::<GetApiVersion>("rs2_get_api_version\0")?;
                    return Ok(rs);
                }
                Err(e) => last = e.to_string(),
            }
        }
        let tried = match library {
            Some(l) => l.display().to_string(),
            None => {
                "librealsense2.so and librealsense2.so.2.50 to 2.70 on the loader's path".to_owned()
            }
        };
        Err(RealSenseError::Missing { tried, last })
    }

    /// The library loaded.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The C function `name` (NUL-terminated) as `T`.
    pub(crate) fn symbol<T: Copy>(&self, name: &'static str) -> Result<T, RealSenseError> {
        // SAFETY: each `T` above is the C prototype of that function in librealsense2's
        // headers (rs.h, rs_context.h, rs_device.h).
        unsafe { self.library.get::<T>(name.as_bytes()) }
            .map(|s| *s)
            .map_err(|e| RealSenseError::Symbol {
                library: self.path.clone(),
                symbol: name.trim_end_matches('\0'),
                message: e.to_string(),
            })
    }

    /// Turns an `rs2_error` into [`RealSenseError::Call`] (and frees it).
    pub(crate) fn check(&self, call: &'static str, error: Err) -> Result<(), RealSenseError> {
        if error.is_null() {
            return Ok(());
        }
        let message = self
            .symbol::<ErrorMessage>("rs2_get_error_message\0")
            .ok()
            .map(|get| {
                // SAFETY: `error` is a live rs2_error; the message lives as long as it.
                let text = unsafe { get(error) };
                if text.is_null() {
                    String::new()
                } else {
                    // SAFETY: a NUL-terminated string owned by the error.
                    unsafe { CStr::from_ptr(text) }
                        .to_string_lossy()
                        .into_owned()
                }
            })
            .unwrap_or_default();
        if let Ok(free) = self.symbol::<FreeError>("rs2_free_error\0") {
            // SAFETY: freed once, not used after.
            unsafe { free(error) };
        }
        Err(RealSenseError::Call { call, message })
    }

    /// The library's API version, `major.minor.patch`.
    pub fn version(&self) -> Result<String, RealSenseError> {
        let get = self.symbol::<GetApiVersion>("rs2_get_api_version\0")?;
        let mut error: Err = std::ptr::null_mut();
        // SAFETY: the prototype matches; `error` is an out-pointer.
        let v = unsafe { get(&mut error) };
        self.check("rs2_get_api_version", error)?;
        Ok(format!("{}.{}.{}", v / 10000, (v / 100) % 100, v % 100))
    }

    /// The cameras attached.
    pub fn devices(&self) -> Result<Vec<RealSenseDevice>, RealSenseError> {
        let api = self.symbol::<GetApiVersion>("rs2_get_api_version\0")?;
        let create_context = self.symbol::<CreateContext>("rs2_create_context\0")?;
        let delete_context = self.symbol::<DeleteHandle>("rs2_delete_context\0")?;
        let query = self.symbol::<QueryDevices>("rs2_query_devices\0")?;
        let count = self.symbol::<DeviceCount>("rs2_get_device_count\0")?;
        let delete_list = self.symbol::<DeleteHandle>("rs2_delete_device_list\0")?;
        let create_device = self.symbol::<CreateDevice>("rs2_create_device\0")?;
        let delete_device = self.symbol::<DeleteHandle>("rs2_delete_device\0")?;
        let supports = self.symbol::<SupportsInfo>("rs2_supports_device_info\0")?;
        let info = self.symbol::<GetInfo>("rs2_get_device_info\0")?;
        let mut error: Err = std::ptr::null_mut();
        // SAFETY (this block): the prototypes match the headers; every handle created is
        // deleted once on every path; strings are copied before their device is deleted.
        unsafe {
            let version = api(&mut error);
            self.check("rs2_get_api_version", error)?;
            let context = create_context(version, &mut error);
            self.check("rs2_create_context", error)?;
            let list = query(context, &mut error);
            if let Err(e) = self.check("rs2_query_devices", error) {
                delete_context(context);
                return Err(e);
            }
            let n = count(list, &mut error);
            let mut result = self
                .check("rs2_get_device_count", error)
                .map(|()| Vec::new());
            for index in 0..n.max(0) {
                let Ok(found) = result.as_mut() else { break };
                let device = create_device(list, index, &mut error);
                if let Err(e) = self.check("rs2_create_device", error) {
                    result = Err(e);
                    break;
                }
                let text = |field: c_int| -> String {
                    let mut e: Err = std::ptr::null_mut();
                    if supports(device, field, &mut e) == 0 || !e.is_null() {
                        let _ = self.check("rs2_supports_device_info", e);
                        return String::new();
                    }
                    let p = info(device, field, &mut e);
                    if self.check("rs2_get_device_info", e).is_err() || p.is_null() {
                        return String::new();
                    }
                    CStr::from_ptr(p).to_string_lossy().into_owned()
                };
                found.push(RealSenseDevice {
                    name: text(INFO_NAME),
                    serial: text(INFO_SERIAL),
                    firmware: text(INFO_FIRMWARE),
                });
                delete_device(device);
            }
            delete_list(list);
            delete_context(context);
            result
        }
    }
}

/// The camera a `kind = "realsense"` rig asks for (`serial`, empty = the only one), or why
/// there is none: the library missing, no camera, another serial, several cameras.
pub fn find_device(
    serial: &str,
    library: Option<&Path>,
) -> Result<(RealSense, RealSenseDevice), String> {
    let rs = RealSense::load(library).map_err(|e| e.to_string())?;
    let version = rs.version().unwrap_or_else(|e| e.to_string());
    let loaded = format!(
        "librealsense2 {version} loaded from {}",
        rs.path().display()
    );
    let devices = rs
        .devices()
        .map_err(|e| format!("{loaded}; listing cameras failed: {e}"))?;
    let wanted: Vec<&RealSenseDevice> = devices
        .iter()
        .filter(|d| serial.is_empty() || d.serial == serial)
        .collect();
    match (wanted.as_slice(), serial.is_empty()) {
        ([d], _) => {
            let d = (*d).clone();
            Ok((rs, d))
        }
        ([], true) => Err(format!(
            "{loaded}, but no RealSense camera is attached (check the USB 3 cable and \
             `rs-enumerate-devices`)"
        )),
        ([], false) => Err(format!(
            "{loaded}, but no attached camera has serial {serial:?} (attached: {})",
            if devices.is_empty() {
                "none".to_owned()
            } else {
                devices
                    .iter()
                    .map(|d| format!("{} {}", d.name, d.serial))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        )),
        (_, _) => Err(format!(
            "{loaded}; {} cameras are attached: name one with [camera] serial",
            wanted.len()
        )),
    }
}

/// The doctor's lines for a RealSense camera.
pub fn doctor(serial: &str, library: Option<&Path>, rig: &Path, report: &mut DeviceReport) {
    match RealSense::load(library) {
        Err(e) => report
            .problems
            .push(format!("camera (rig file {}): {e}", rig.display())),
        Ok(rs) => {
            match rs.version() {
                Ok(v) => report.lines.push(format!(
                    "camera: librealsense2 {v} loaded from {}",
                    rs.path().display()
                )),
                Err(e) => report.problems.push(format!("camera: {e}")),
            }
            match rs.devices() {
                Err(e) => report.problems.push(format!("camera: {e}")),
                Ok(devices) => {
                    for d in &devices {
                        report.lines.push(format!(
                            "camera: {} serial {} firmware {}: {}",
                            d.name,
                            d.serial,
                            d.firmware,
                            RealSenseModel::from_name(&d.name).describe()
                        ));
                    }
                    if let Err(why) = find_device(serial, library) {
                        report.problems.push(format!("camera: {why}"));
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod model_tests {
    use super::RealSenseModel;

    #[test]
    fn models_are_told_apart_by_the_devices_name() {
        for (name, model) in [
            ("Intel RealSense D405", RealSenseModel::D405),
            ("Intel RealSense D415", RealSenseModel::D415),
            ("Intel RealSense D435", RealSenseModel::D435),
            ("Intel RealSense D435I", RealSenseModel::D435),
            ("Intel RealSense D455", RealSenseModel::D455),
            ("softspin software camera", RealSenseModel::Other),
            ("Intel RealSense D4050", RealSenseModel::Other),
        ] {
            assert_eq!(RealSenseModel::from_name(name), model, "{name}");
        }
    }
}
