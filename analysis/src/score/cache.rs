//! The segmentation's output cached on disk: per frame, the masked pixels with their depth and
//! marker colour, plus the trial's calibration and metadata, so re-scoring with another
//! lambda, n or box runs no model and never opens the trial file.
//!
//! Entries are keyed by SHA-256 of the trial file's content and the segmenter's identity
//! (model name and file hashes). A small stat record per trial path (size, modification time,
//! content hash) lets a re-score skip reading and hashing an unchanged file, as git's index
//! does; a file whose size or time changed is hashed again.
//!
//! Every entry ends in the SHA-256 of all its bytes before it, and its header names the trial
//! content it was made from: an entry with any byte changed is a damaged entry, a miss that
//! is computed again and rewritten ([`load`] says why), never a hit with other masks.
//!
//! ```text
//! CACHE/KEY.seg          magic "SSSEG003", u32 header length, JSON header, then per frame:
//!                        u32 index, u64 time_ns, u32 runs, runs x (u32 start, u16 length),
//!                        u32 pixels, depth u16 x pixels, marker class u8 x pixels;
//!                        then SHA-256 (32 bytes) of everything before it
//! CACHE/stat/PATHKEY.json  {"len", "modified_ns", "sha256"} of one trial path
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use softspin_schemas::atomic_file::{TEMPORARY_MARKER, write_atomically};

use crate::score::segmented::SegmentedFrame;
use crate::score::tables::TrialRow;
use softspin_schemas::camera::Intrinsics;

const MAGIC: &[u8; 8] = b"SSSEG003";

/// Bytes of the checksum at the end of an entry.
const CHECKSUM_BYTES: usize = 32;

/// Hex SHA-256 of bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The cache key of a trial: SHA-256 over the file's content hash and the segmenter's id.
pub fn cache_key(content_sha256: &str, segmenter_id: &str) -> String {
    let mut h = Sha256::new();
    h.update(content_sha256.as_bytes());
    h.update(b"\0segmenter\0");
    h.update(segmenter_id.as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct StatRecord {
    len: u64,
    modified_ns: u128,
    sha256: String,
}

fn stat_path(dir: &Path, trial: &Path) -> PathBuf {
    let abs = std::fs::canonicalize(trial).unwrap_or_else(|_| trial.to_path_buf());
    let key = sha256_hex(abs.to_string_lossy().as_bytes());
    dir.join("stat").join(format!("{key}.json"))
}

fn stat_of(trial: &Path) -> Option<(u64, u128)> {
    let m = std::fs::metadata(trial).ok()?;
    let modified = m.modified().ok()?;
    let ns = modified
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?
        .as_nanos();
    Some((m.len(), ns))
}

/// The content hash of `trial` recorded earlier, if the file's size and modification time
/// are unchanged since.
pub fn known_content_hash(dir: &Path, trial: &Path) -> Option<String> {
    let (len, modified_ns) = stat_of(trial)?;
    let text = std::fs::read_to_string(stat_path(dir, trial)).ok()?;
    let rec: StatRecord = serde_json::from_str(&text).ok()?;
    (rec.len == len && rec.modified_ns == modified_ns).then_some(rec.sha256)
}

/// Records the content hash of `trial` against its current size and modification time.
pub fn remember_content_hash(dir: &Path, trial: &Path, sha256: &str) -> std::io::Result<()> {
    let Some((len, modified_ns)) = stat_of(trial) else {
        return Ok(());
    };
    let path = stat_path(dir, trial);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let rec = StatRecord {
        len,
        modified_ns,
        sha256: sha256.to_string(),
    };
    let text = serde_json::to_string(&rec).map_err(std::io::Error::other)?;
    write_atomically(&path, text.as_bytes())
}

/// What the cache keeps of a trial besides its frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CachedHeader {
    /// Segmenter that made the masks.
    pub segmenter: String,
    /// SHA-256 of the trial file the masks were made from.
    pub content_sha256: String,
    /// Intrinsics `[width, height, fx, fy, cx, cy]`.
    pub calibration: [f64; 6],
    /// Trial id, object, campaign, candidate.
    pub ids: [String; 4],
    /// Generation.
    pub generation: Option<u32>,
    /// Servo deltas, degrees.
    pub servo_deltas_deg: Option<[f64; 6]>,
    /// Catch delay, seconds.
    pub catch_delay_secs: Option<f64>,
    /// Grasp offset, millimetres.
    pub grasp_offset_mm: Option<f64>,
}

impl CachedHeader {
    /// The header of a trial about to be cached.
    pub fn new(
        segmenter: &str,
        content_sha256: &str,
        k: &Intrinsics,
        row: &TrialRow,
    ) -> CachedHeader {
        CachedHeader {
            segmenter: segmenter.into(),
            content_sha256: content_sha256.into(),
            calibration: [
                f64::from(k.width),
                f64::from(k.height),
                k.fx,
                k.fy,
                k.cx,
                k.cy,
            ],
            ids: [
                row.trial_id.clone(),
                row.object.clone(),
                row.campaign.clone(),
                row.candidate.clone(),
            ],
            generation: row.generation,
            servo_deltas_deg: row.servo_deltas_deg,
            catch_delay_secs: row.catch_delay_secs,
            grasp_offset_mm: row.grasp_offset_mm,
        }
    }

    /// The calibration it holds.
    pub fn calibration(&self) -> Intrinsics {
        let c = self.calibration;
        Intrinsics {
            width: c[0] as u32,
            height: c[1] as u32,
            fx: c[2],
            fy: c[3],
            cx: c[4],
            cy: c[5],
        }
    }

    /// Fills a trial row's identity and action.
    pub fn fill(&self, row: &mut TrialRow) {
        let [id, object, campaign, candidate] = self.ids.clone();
        row.trial_id = id;
        row.object = object;
        row.campaign = campaign;
        row.candidate = candidate;
        row.generation = self.generation;
        row.servo_deltas_deg = self.servo_deltas_deg;
        row.catch_delay_secs = self.catch_delay_secs;
        row.grasp_offset_mm = self.grasp_offset_mm;
    }
}

fn entry_path(dir: &Path, key: &str) -> PathBuf {
    dir.join(format!("{key}.seg"))
}

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        if self.0.len() < n {
            return None;
        }
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        Some(a)
    }
    fn u32(&mut self) -> Option<u32> {
        let b = self.take(4)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Some(u64::from_le_bytes(a))
    }
}

/// A cache entry that exists but cannot be used: changed bytes, cut, or not what it names.
#[derive(Debug, thiserror::Error)]
#[error("cache entry {path} is damaged ({reason}); computing it again")]
pub struct CacheDamage {
    /// The entry.
    pub path: PathBuf,
    /// What is wrong with it.
    pub reason: String,
}

/// Loads an entry: `Ok(None)` when there is none, an error when it is there but cannot be
/// used (its checksum fails, it is cut, it does not parse, or an older softspin wrote it);
/// either way it is computed again.
pub fn load(
    dir: &Path,
    key: &str,
) -> Result<Option<(CachedHeader, Vec<SegmentedFrame>)>, CacheDamage> {
    let path = entry_path(dir, key);
    let Ok(bytes) = std::fs::read(&path) else {
        return Ok(None);
    };
    let damaged = |reason: &str| CacheDamage {
        path: path.clone(),
        reason: reason.into(),
    };
    if bytes.len() < MAGIC.len() + CHECKSUM_BYTES || !bytes.starts_with(MAGIC) {
        return Err(damaged(
            "too short, or not an SSSEG003 entry (damaged, or written by an older softspin)",
        ));
    }
    let (body, sum) = bytes.split_at(bytes.len() - CHECKSUM_BYTES);
    if Sha256::digest(body).as_slice() != sum {
        return Err(damaged("its SHA-256 does not match its content"));
    }
    parse(body)
        .map(Some)
        .ok_or_else(|| damaged("its checksum matches but it does not parse"))
}

fn parse(bytes: &[u8]) -> Option<(CachedHeader, Vec<SegmentedFrame>)> {
    let mut r = Bytes(bytes);
    if r.take(8)? != MAGIC {
        return None;
    }
    let header_len = r.u32()? as usize;
    let header: CachedHeader = serde_json::from_slice(r.take(header_len)?).ok()?;
    let pixels_total = (header.calibration[0] * header.calibration[1]) as u64;
    let count = r.u32()? as usize;
    let mut frames = Vec::with_capacity(count.min(100_000));
    for _ in 0..count {
        let mut f = SegmentedFrame {
            index: r.u32()?,
            time_ns: r.u64()?,
            ..Default::default()
        };
        let runs = r.u32()? as usize;
        let run_bytes = r.take(runs.checked_mul(6)?)?;
        for run in run_bytes.chunks_exact(6) {
            let start = u32::from_le_bytes([run[0], run[1], run[2], run[3]]);
            let len = u16::from_le_bytes([run[4], run[5]]);
            if u64::from(start) + u64::from(len) > pixels_total {
                return None;
            }
            f.pixels.extend(start..start + u32::from(len));
        }
        let n = r.u32()? as usize;
        if n != f.pixels.len() {
            return None;
        }
        let depth = r.take(n.checked_mul(2)?)?;
        f.depth_mm = depth
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        f.marker = r.take(n)?.to_vec();
        frames.push(f);
    }
    r.0.is_empty().then_some((header, frames))
}

/// Removes temporary files that writers killed mid-write left in the cache (`.NAME.tmp-...`,
/// never read as entries) once they are older than `age`; returns how many went. A live
/// writer's temporary file is younger than a minute (an entry is written from memory in one
/// go), so an hour is safe on a filesystem shared by many nodes.
pub fn sweep_stale_temporaries(dir: &Path, age: std::time::Duration) -> usize {
    let now = std::time::SystemTime::now();
    let mut removed = 0;
    for folder in [dir.to_path_buf(), dir.join("stat")] {
        let Ok(entries) = std::fs::read_dir(&folder) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name();
            let name = name.to_string_lossy();
            if !(name.starts_with('.') && name.contains(TEMPORARY_MARKER)) {
                continue;
            }
            let old = e
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| now.duration_since(t).ok())
                .is_some_and(|d| d >= age);
            // Another node may have removed it first: that is fine.
            if old && std::fs::remove_file(e.path()).is_ok() {
                removed += 1;
            }
        }
    }
    removed
}

/// Stores an entry atomically (a temporary file of this writer's own, then a rename), so
/// writers of the same key at once, on one machine or many sharing the folder, leave one
/// whole entry, and a reader sees the old entry, the new one, or none, never part of one.
pub fn store(
    dir: &Path,
    key: &str,
    header: &CachedHeader,
    frames: &[SegmentedFrame],
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let head = serde_json::to_vec(header).map_err(std::io::Error::other)?;
    let mut out = Vec::with_capacity(64 + head.len() + frames.len() * 20_000);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(head.len() as u32).to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(&(frames.len() as u32).to_le_bytes());
    for f in frames {
        out.extend_from_slice(&f.index.to_le_bytes());
        out.extend_from_slice(&f.time_ns.to_le_bytes());
        // Runs of consecutive pixel indices (a run is cut at 65535 pixels).
        let mut runs: Vec<(u32, u16)> = Vec::new();
        for &p in &f.pixels {
            match runs.last_mut() {
                Some((start, len)) if *start + u32::from(*len) == p && *len < u16::MAX => *len += 1,
                _ => runs.push((p, 1)),
            }
        }
        out.extend_from_slice(&(runs.len() as u32).to_le_bytes());
        for (start, len) in runs {
            out.extend_from_slice(&start.to_le_bytes());
            out.extend_from_slice(&len.to_le_bytes());
        }
        out.extend_from_slice(&(f.pixels.len() as u32).to_le_bytes());
        for d in &f.depth_mm {
            out.extend_from_slice(&d.to_le_bytes());
        }
        out.extend_from_slice(&f.marker);
    }
    let sum = Sha256::digest(&out);
    out.extend_from_slice(&sum);
    write_atomically(&entry_path(dir, key), &out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames() -> Vec<SegmentedFrame> {
        vec![
            SegmentedFrame {
                index: 0,
                time_ns: 0,
                pixels: vec![5, 6, 7, 100, 70_000, 70_001],
                depth_mm: vec![400, 0, 401, 402, 65_535, 1],
                marker: vec![0, 1, 2, 0, 0, 1],
            },
            SegmentedFrame {
                index: 1,
                time_ns: 33_333_333,
                ..Default::default()
            },
        ]
    }

    fn header() -> CachedHeader {
        CachedHeader::new(
            "onnx:test",
            "c0ffee",
            &Intrinsics::D435_640X480,
            &TrialRow {
                trial_id: "c/x".into(),
                generation: Some(3),
                grasp_offset_mm: Some(-4.5),
                ..Default::default()
            },
        )
    }

    #[test]
    fn an_entry_reads_back_as_written() {
        let dir = tempfile::tempdir().unwrap();
        store(dir.path(), "k", &header(), &frames()).unwrap();
        let (h, f) = load(dir.path(), "k").unwrap().unwrap();
        assert_eq!(h, header());
        assert_eq!(f, frames());
    }

    #[test]
    fn truncated_entry_is_a_miss_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        store(dir.path(), "k", &header(), &frames()).unwrap();
        let p = entry_path(dir.path(), "k");
        let bytes = std::fs::read(&p).unwrap();
        for cut in [0, 7, 12, bytes.len() / 2, bytes.len() - 1] {
            std::fs::write(&p, &bytes[..cut]).unwrap();
            assert!(load(dir.path(), "k").is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn any_changed_byte_of_an_entry_is_damage_not_a_hit() {
        let dir = tempfile::tempdir().unwrap();
        store(dir.path(), "k", &header(), &frames()).unwrap();
        let p = entry_path(dir.path(), "k");
        let bytes = std::fs::read(&p).unwrap();
        for at in 0..bytes.len() {
            let mut changed = bytes.clone();
            changed[at] ^= 0x01;
            std::fs::write(&p, &changed).unwrap();
            let e = load(dir.path(), "k").unwrap_err();
            assert!(e.to_string().contains("damaged"), "byte {at}: {e}");
        }
        std::fs::write(&p, &bytes).unwrap();
        assert!(load(dir.path(), "k").unwrap().is_some());
        std::fs::remove_file(&p).unwrap();
        assert!(
            load(dir.path(), "k").unwrap().is_none(),
            "absent is a plain miss"
        );
    }

    #[test]
    fn concurrent_writers_of_one_key_leave_a_whole_entry_and_readers_never_see_part_of_one() {
        let dir = tempfile::tempdir().unwrap();
        let writers: Vec<Vec<SegmentedFrame>> = (0..4u32)
            .map(|w| {
                let mut f = frames();
                f[1].pixels = (0..2000 * (w + 1)).collect();
                f[1].depth_mm = vec![400; f[1].pixels.len()];
                f[1].marker = vec![0; f[1].pixels.len()];
                f
            })
            .collect();
        let stop = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            let reader = s.spawn(|| {
                let mut hits = 0;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    match load(dir.path(), "k") {
                        Ok(Some((_, f))) => {
                            assert!(writers.contains(&f), "a hit is one writer's whole entry");
                            hits += 1;
                        }
                        Ok(None) => {}
                        Err(e) => panic!("a reader saw part of an entry: {e}"),
                    }
                }
                hits
            });
            let handles: Vec<_> = writers
                .iter()
                .map(|f| {
                    s.spawn(|| {
                        (0..25)
                            .map(|_| store(dir.path(), "k", &header(), f))
                            .collect::<Result<Vec<()>, _>>()
                    })
                })
                .collect();
            let written: Vec<_> = handles.into_iter().map(|h| h.join()).collect();
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            let hits = reader.join();
            for w in written {
                assert!(matches!(w, Ok(Ok(_))), "a writer failed: {w:?}");
            }
            assert!(hits.unwrap() > 0);
        });
        let (_, f) = load(dir.path(), "k").unwrap().unwrap();
        assert!(writers.contains(&f));
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(left, vec!["k.seg".to_string()], "no temporary file left");
    }

    #[test]
    fn a_killed_writers_temporary_file_is_never_an_entry_and_is_swept_when_old() {
        let dir = tempfile::tempdir().unwrap();
        // What a writer killed mid-write leaves: part of an entry under a temporary name.
        store(dir.path(), "k", &header(), &frames()).unwrap();
        let whole = std::fs::read(entry_path(dir.path(), "k")).unwrap();
        std::fs::remove_file(entry_path(dir.path(), "k")).unwrap();
        let tmp = dir.path().join(".k.seg.tmp-4242-0-000000001");
        std::fs::write(&tmp, &whole[..whole.len() / 2]).unwrap();
        assert!(
            load(dir.path(), "k").unwrap().is_none(),
            "a miss, not a hit"
        );
        assert_eq!(
            sweep_stale_temporaries(dir.path(), std::time::Duration::from_secs(3600)),
            0,
            "a young temporary file may be a live writer's"
        );
        assert!(tmp.exists());
        assert_eq!(
            sweep_stale_temporaries(dir.path(), std::time::Duration::ZERO),
            1
        );
        assert!(!tmp.exists());
    }

    #[test]
    fn a_changed_file_is_not_taken_for_the_recorded_hash() {
        let dir = tempfile::tempdir().unwrap();
        let trial = dir.path().join("t.mcap");
        std::fs::write(&trial, b"one").unwrap();
        remember_content_hash(dir.path(), &trial, "h1").unwrap();
        assert_eq!(
            known_content_hash(dir.path(), &trial).as_deref(),
            Some("h1")
        );
        std::fs::write(&trial, b"three").unwrap();
        assert_eq!(known_content_hash(dir.path(), &trial), None);
    }
}
