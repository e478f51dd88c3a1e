//! The segmenter's output cached on disk, keyed by the trial file's content hash, the
//! segmenter's identity and the settings that affect it, so changing lambda, n or the box
//! re-scores without segmenting again.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use softspin_recorder::sim::render::{decode_mask_runs, encode_mask_runs};

/// Identity of the segmenter whose masks are cached (bump when its output changes).
pub const SEGMENTER_ID: &str = "region-v1";

/// The cache key of a trial: SHA-256 over the file's bytes and the segmenter's identity.
pub fn cache_key(trial_bytes: &[u8], segmenter_id: &str) -> String {
    let mut h = Sha256::new();
    h.update(trial_bytes);
    h.update(b"\0segmenter\0");
    h.update(segmenter_id.as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn path_for(dir: &Path, key: &str) -> PathBuf {
    dir.join(format!("{key}.masks"))
}

/// Loads cached masks; `None` when absent or unreadable (then they are computed again).
pub fn load(dir: &Path, key: &str, pixels: usize) -> Option<Vec<Vec<bool>>> {
    let bytes = std::fs::read(path_for(dir, key)).ok()?;
    let mut words = bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]));
    if words.next()? != 0x534B_534D {
        return None;
    }
    let frames = words.next()? as usize;
    let mut out = Vec::with_capacity(frames);
    for _ in 0..frames {
        let n = words.next()? as usize;
        let runs: Vec<u32> = words.by_ref().take(n).collect();
        out.push(decode_mask_runs(&runs, pixels)?);
    }
    Some(out)
}

/// Stores masks atomically (temporary file, then rename); failures only cost a recompute.
pub fn store(dir: &Path, key: &str, masks: &[Vec<bool>]) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut words = vec![0x534B_534Du32, masks.len() as u32];
    for m in masks {
        let r = encode_mask_runs(m);
        words.push(r.len() as u32);
        words.extend(r);
    }
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    softspin_recorder::atomic_file::write_atomically(&path_for(dir, key), &bytes)
}
