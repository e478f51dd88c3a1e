//! Video encoding through an `ffmpeg` process (Debian's links SVT-AV1, x264 and x265): raw
//! frames written to its standard input, an MP4 out. Colour as LeRobot encodes it by default
//! (AV1 `libsvtav1`, `yuv420p`, GOP 2, crf 30, preset 12; or h264/hevc), depth as LeRobot 0.6
//! stores it (lossless HEVC `gray12le` of 12-bit codes). Every stream's time base is
//! `1/fps`, so frame `i` is at exactly `i / fps` and episodes joined by stream copy
//! ([`concatenate`]) stay on the grid.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

/// The colour codec (`--codec`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Codec {
    /// AV1 through SVT-AV1 (LeRobot's default).
    Av1,
    /// H.264 through x264.
    H264,
    /// HEVC through x265.
    Hevc,
}

impl Codec {
    /// ffmpeg's encoder.
    pub fn encoder(self) -> &'static str {
        match self {
            Codec::Av1 => "libsvtav1",
            Codec::H264 => "libx264",
            Codec::Hevc => "libx265",
        }
    }

    /// The codec's name as `info.json` records it (`video.codec`, PyAV's canonical name).
    pub fn name(self) -> &'static str {
        match self {
            Codec::Av1 => "av1",
            Codec::H264 => "h264",
            Codec::Hevc => "hevc",
        }
    }

    /// The encoder's preset as LeRobot records it (`video.preset`).
    pub fn preset(self) -> serde_json::Value {
        match self {
            Codec::Av1 => serde_json::json!(12),
            Codec::H264 | Codec::Hevc => serde_json::json!("medium"),
        }
    }
}

/// The colour encoder's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColourEncoding {
    /// Codec.
    pub codec: Codec,
    /// Constant rate factor (LeRobot's default 30).
    pub crf: u32,
}

/// x265's preset for the lossless depth video.
pub const DEPTH_PRESET: &str = "ultrafast";

/// LeRobot's GOP size (`g`): a key frame every 2 frames, so a random frame decodes fast.
pub const GOP: u32 = 2;

/// Why a video could not be made.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// ffmpeg could not be started.
    #[error(
        "cannot run {program}: {source} (the export encodes through ffmpeg: scripts/setup.sh \
         installs Debian's; SOFTSPIN_FFMPEG names another)"
    )]
    Start {
        /// The program.
        program: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// ffmpeg lacks an encoder.
    #[error(
        "{program} has no {encoder} encoder (Debian's ffmpeg has libsvtav1, libx264 and libx265)"
    )]
    MissingEncoder {
        /// The program.
        program: String,
        /// The encoder asked for.
        encoder: &'static str,
    },
    /// ffmpeg failed making a file.
    #[error("ffmpeg failed making {path}: {log}")]
    Failed {
        /// The video.
        path: PathBuf,
        /// The end of ffmpeg's log.
        log: String,
    },
    /// Reading or writing a file or the pipe failed.
    #[error("{path}: {source}")]
    Io {
        /// The video or its log.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The ffmpeg program: `SOFTSPIN_FFMPEG`, else `ffmpeg` on the path.
pub fn ffmpeg_program() -> String {
    std::env::var("SOFTSPIN_FFMPEG").unwrap_or_else(|_| "ffmpeg".into())
}

/// Checks once, before any work, that ffmpeg runs and has `encoders`.
pub fn check_ffmpeg(encoders: &[&'static str]) -> Result<(), EncodeError> {
    let program = ffmpeg_program();
    let out = Command::new(&program)
        .args(["-hide_banner", "-encoders"])
        .stdin(Stdio::null())
        .output()
        .map_err(|source| EncodeError::Start {
            program: program.clone(),
            source,
        })?;
    let listed = String::from_utf8_lossy(&out.stdout);
    for &encoder in encoders {
        if !listed
            .lines()
            .any(|l| l.split_whitespace().nth(1) == Some(encoder))
        {
            return Err(EncodeError::MissingEncoder {
                program: program.clone(),
                encoder,
            });
        }
    }
    Ok(())
}

/// One video being encoded: frames go to ffmpeg's standard input, its log to a file beside
/// the video (`VIDEO.log`, removed when it succeeds).
pub struct Encoder {
    child: Child,
    stdin: Option<ChildStdin>,
    out: PathBuf,
    log: PathBuf,
}

/// The options every ffmpeg run here starts with: no terminal input, errors only, overwrite
/// (the output is always a temporary file of ours).
const QUIET: [&str; 5] = ["-nostdin", "-hide_banner", "-loglevel", "error", "-y"];

fn raw_input(pix_fmt: &str, (width, height): (u32, u32), fps: u32) -> Vec<String> {
    QUIET
        .iter()
        .chain(&[
            "-f",
            "rawvideo",
            "-pix_fmt",
            pix_fmt,
            "-s",
            &format!("{width}x{height}"),
            "-framerate",
            &fps.to_string(),
            "-i",
            "-",
        ])
        .map(|s| s.to_string())
        .collect()
}

fn container(fps: u32, out: &Path) -> Vec<String> {
    vec![
        "-video_track_timescale".into(),
        fps.to_string(),
        "-movflags".into(),
        "+faststart".into(),
        "-f".into(),
        "mp4".into(),
        out.display().to_string(),
    ]
}

impl Encoder {
    /// A colour video of `size` (width, height) `rgb8` frames.
    pub fn colour(
        out: &Path,
        size: (u32, u32),
        fps: u32,
        enc: ColourEncoding,
    ) -> Result<Encoder, EncodeError> {
        let mut args = raw_input("rgb24", size, fps);
        args.extend(
            [
                "-c:v",
                enc.codec.encoder(),
                "-pix_fmt",
                "yuv420p",
                "-g",
                &GOP.to_string(),
                "-crf",
                &enc.crf.to_string(),
            ]
            .map(String::from),
        );
        match enc.codec {
            Codec::Av1 => {
                args.extend(["-preset", "12", "-svtav1-params", "fast-decode=0"].map(String::from))
            }
            // No B-frames: presentation order is decoding order.
            Codec::H264 => args.extend(["-preset", "medium", "-bf", "0"].map(String::from)),
            Codec::Hevc => args.extend(
                [
                    "-preset",
                    "medium",
                    "-x265-params",
                    "bframes=0:log-level=error",
                ]
                .map(String::from),
            ),
        }
        args.extend(container(fps, out));
        Encoder::start(out, &args)
    }

    /// A depth video of `size` frames of 12-bit codes (little-endian `u16`), lossless HEVC.
    pub fn depth(out: &Path, size: (u32, u32), fps: u32) -> Result<Encoder, EncodeError> {
        let mut args = raw_input("gray12le", size, fps);
        args.extend(
            [
                "-c:v",
                "libx265",
                "-pix_fmt",
                "gray12le",
                "-g",
                &GOP.to_string(),
                // Lossless: the preset trades only speed for size (ultrafast: a third of
                // medium's time for 9% more bytes on the simulated rig's depth).
                "-preset",
                DEPTH_PRESET,
                "-x265-params",
                "lossless=1:bframes=0:log-level=error",
            ]
            .map(String::from),
        );
        args.extend(container(fps, out));
        Encoder::start(out, &args)
    }

    fn start(out: &Path, args: &[String]) -> Result<Encoder, EncodeError> {
        let program = ffmpeg_program();
        let log = log_path(out);
        let log_file = std::fs::File::create(&log).map_err(|source| EncodeError::Io {
            path: log.clone(),
            source,
        })?;
        let mut child = Command::new(&program)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(log_file)
            .spawn()
            .map_err(|source| EncodeError::Start { program, source })?;
        let stdin = child.stdin.take();
        Ok(Encoder {
            child,
            stdin,
            out: out.into(),
            log,
        })
    }

    /// Writes one frame's bytes.
    pub fn write(&mut self, frame: &[u8]) -> Result<(), EncodeError> {
        let Some(stdin) = self.stdin.as_mut() else {
            return Ok(());
        };
        if stdin.write_all(frame).is_err() {
            // ffmpeg stopped reading: its log says why.
            self.stdin = None;
            let _ = self.child.wait();
            return Err(self.failure());
        }
        Ok(())
    }

    /// Closes the input and waits for the video to be written.
    pub fn finish(mut self) -> Result<(), EncodeError> {
        drop(self.stdin.take());
        let status = self.child.wait().map_err(|source| EncodeError::Io {
            path: self.out.clone(),
            source,
        })?;
        if !status.success() {
            return Err(self.failure());
        }
        let _ = std::fs::remove_file(&self.log);
        Ok(())
    }

    fn failure(&self) -> EncodeError {
        EncodeError::Failed {
            path: self.out.clone(),
            log: log_tail(&self.log),
        }
    }
}

impl Drop for Encoder {
    fn drop(&mut self) {
        // An encoder abandoned mid-video (the trial failed) is stopped, not left running.
        if self.stdin.is_some() {
            drop(self.stdin.take());
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn log_path(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".log");
    out.with_file_name(name)
}

fn log_tail(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = lines[lines.len().saturating_sub(6)..].join(" | ");
    if tail.is_empty() {
        "no message (see the exit status)".into()
    } else {
        tail
    }
}

/// Joins `inputs` (same codec, size and rate) into `out` by stream copy (ffmpeg's concat
/// demuxer, what LeRobot's `concatenate_video_files` does): episode `k` starts at the sum of
/// the earlier ones' frame counts over `fps`.
pub fn concatenate(inputs: &[PathBuf], out: &Path, fps: u32) -> Result<(), EncodeError> {
    if let [one] = inputs {
        return std::fs::copy(one, out)
            .map(|_| ())
            .map_err(|source| EncodeError::Io {
                path: out.into(),
                source,
            });
    }
    let list = out.with_extension("ffconcat");
    let mut text = String::from("ffconcat version 1.0\n");
    for p in inputs {
        let absolute = std::path::absolute(p).unwrap_or_else(|_| p.clone());
        text.push_str(&format!(
            "file '{}'\n",
            absolute.display().to_string().replace('\'', "'\\''")
        ));
    }
    std::fs::write(&list, text).map_err(|source| EncodeError::Io {
        path: list.clone(),
        source,
    })?;
    let log = log_path(out);
    let log_file = std::fs::File::create(&log).map_err(|source| EncodeError::Io {
        path: log.clone(),
        source,
    })?;
    let program = ffmpeg_program();
    let mut args: Vec<String> = QUIET
        .iter()
        .chain(&["-f", "concat", "-safe", "0", "-i"])
        .map(|s| s.to_string())
        .collect();
    args.push(list.display().to_string());
    args.extend(["-c", "copy"].map(String::from));
    args.extend(container(fps, out));
    let status = Command::new(&program)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log_file)
        .status()
        .map_err(|source| EncodeError::Start { program, source })?;
    let _ = std::fs::remove_file(&list);
    if !status.success() {
        return Err(EncodeError::Failed {
            path: out.into(),
            log: log_tail(&log),
        });
    }
    let _ = std::fs::remove_file(&log);
    Ok(())
}
