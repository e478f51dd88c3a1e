//! The one trial-file reader (`softspin-trial`): one topic of a finished trial is read by
//! index, touching only the chunks that hold it; a cut trial is read linearly.

use std::io::{Read, Seek, SeekFrom};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use prost::Message;
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::softspin::sim::TrialOutcome;
use softspin_schemas::topics;
use softspin_trial::TrialFile;

use crate::common::*;

/// A reader that counts the bytes read through it.
struct CountingReader<R> {
    inner: R,
    read: Arc<AtomicU64>,
}

impl<R: Read> Read for CountingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

impl<R: Seek> Seek for CountingReader<R> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

#[test]
fn the_outcome_of_a_full_size_trial_is_read_through_the_index_in_under_a_megabyte() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(&plan, "pen1", &[("spin", s, d, g)]);
    let trials = dir.path().join("trials");
    record("pen1", &plan, &trials, 3);
    let path = trials.join("spin.mcap");
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(size > 50_000_000, "a full trial is tens of MB, got {size}");

    let read = Arc::new(AtomicU64::new(0));
    let reader = CountingReader {
        inner: std::fs::File::open(&path).unwrap(),
        read: read.clone(),
    };
    let mut file = TrialFile::from_reader(&path, reader).unwrap();
    assert!(file.has_summary());
    let (t, outcome) = file
        .read_last::<TrialOutcome>(topics::SIM_OUTCOME)
        .unwrap()
        .expect("a simulated trial has an outcome");
    let outcome_bytes = read.load(Ordering::Relaxed);
    assert!(
        outcome_bytes < 1_000_000,
        "read {outcome_bytes} bytes of a {size}-byte trial to find its outcome"
    );
    let (_, meta) = file
        .read_last::<TrialMetadata>(topics::METADATA)
        .unwrap()
        .unwrap();
    let bytes_read = read.load(Ordering::Relaxed);
    assert!(
        bytes_read < 1_000_000,
        "read {bytes_read} bytes of a {size}-byte trial to find its outcome and metadata"
    );

    // The same messages as a full scan of the file finds.
    let all = messages(&path);
    let (t_scan, data) = all
        .iter()
        .filter(|m| m.0 == topics::SIM_OUTCOME.name)
        .map(|m| (m.1, m.2.clone()))
        .next_back()
        .unwrap();
    assert_eq!(
        (t, outcome),
        (t_scan, TrialOutcome::decode(&*data).unwrap())
    );
    assert!(outcome.success, "GOOD_PEN1 spins pen 1");
    assert!(meta.complete && meta.frame_count == 120, "{meta:?}");
}
