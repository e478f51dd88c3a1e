//! Damaged trial files: a corpus of damaged copies of one recorded trial, made here
//! with a fixed seed (cuts in every record kind, bit flips in chunk data, chunk headers and
//! sizes, summary and footer, 4 KiB overwrites), scored and inspected: no panic, no run over
//! 30 s, and every copy either scores exactly as the clean file (damage confined to the
//! summary or footer) or is an error row; the batch exits 1 whenever a row has an error.
//! Also: `--allow-damaged` marks what it scored, `inspect` names the chunk that fails its CRC,
//! and a damaged segment-cache entry is recomputed.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use softspin_schemas::rng::SplitMix64;

use crate::common::*;

/// One record of an MCAP file, found by its opcode and length prefix.
#[derive(Debug, Clone, Copy)]
pub struct Rec {
    /// Opcode.
    pub opcode: u8,
    /// Offset of the record in the file.
    pub offset: usize,
    /// Bytes of the record, prefix included.
    pub len: usize,
}

/// Opcodes of the records a trial holds.
pub mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Every record of an intact MCAP file, from the header to the footer.
pub fn records(bytes: &[u8]) -> Vec<Rec> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push(Rec {
            opcode: bytes[at],
            offset: at,
            len: 9 + len,
        });
        if bytes[at] == op::FOOTER {
            break;
        }
        at += 9 + len;
    }
    out
}

/// A field of a record: its name, offset in the file and width in bytes.
pub type Field = (&'static str, usize, usize);

/// Where a chunk record's fields are, and the range of its compressed records.
pub fn chunk_fields(bytes: &[u8], c: Rec) -> (Vec<Field>, (usize, usize)) {
    let b = c.offset + 9;
    let comp_len = u32::from_le_bytes(bytes[b + 28..b + 32].try_into().unwrap()) as usize;
    let size_at = b + 32 + comp_len;
    let compressed = u64::from_le_bytes(bytes[size_at..size_at + 8].try_into().unwrap()) as usize;
    let fields = vec![
        ("opcode", c.offset, 1),
        ("record length", c.offset + 1, 8),
        ("message start time", b, 8),
        ("message end time", b + 8, 8),
        ("uncompressed size", b + 16, 8),
        ("uncompressed CRC", b + 24, 4),
        ("compression length", b + 28, 4),
        ("compression", b + 32, comp_len),
        ("compressed size", size_at, 8),
    ];
    (fields, (size_at + 8, size_at + 8 + compressed))
}

/// Records one short trial (pen 1, the initial action, seed 3) into `dir/trials`.
pub fn record_one(dir: &Path) -> PathBuf {
    let plan = dir.join("plan.json");
    write_plan(
        &plan,
        "pen1",
        &[("t000", [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0], 0.25, 0.0)],
    );
    let trials = dir.join("trials");
    record("pen1", &plan, &trials, 3);
    trials.join("t000.mcap")
}

/// Runs a command with a time limit, killing it past the limit; returns its output and how
/// long it ran.
pub fn run_limited(cmd: &mut Command, limit: Duration) -> (Output, Duration) {
    let started = Instant::now();
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Drain the pipes on threads so a chatty child never blocks.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut out, &mut v).unwrap();
        v
    });
    let t_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut err, &mut v).unwrap();
        v
    });
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if started.elapsed() > limit {
            child.kill().unwrap();
            let _ = child.wait();
            panic!("{cmd:?} ran past {limit:?}: killed");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let elapsed = started.elapsed();
    let output = Output {
        status,
        stdout: t_out.join().unwrap(),
        stderr: t_err.join().unwrap(),
    };
    (output, elapsed)
}

/// A CSV table as polars writes it (quoted fields with commas), rows by column name.
pub fn read_csv(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = Vec::new();
    let (mut field, mut row, mut quoted) = (String::new(), Vec::new(), false);
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ',' if !quoted => row.push(std::mem::take(&mut field)),
            '\n' if !quoted => {
                row.push(std::mem::take(&mut field));
                lines.push(std::mem::take(&mut row));
            }
            c => field.push(c),
        }
    }
    let header = lines.remove(0);
    lines
        .into_iter()
        .map(|r| header.iter().cloned().zip(r).collect())
        .collect()
}

/// How a copy differs from the trial.
#[derive(Debug, Clone)]
enum Edit {
    /// The first `n` bytes only.
    Cut(usize),
    /// One bit flipped: byte, mask.
    Flip(usize, u8),
    /// Bytes overwritten from an offset.
    Overwrite(usize, Vec<u8>),
}

/// A damaged copy: its name, its edit, and whether the damage is confined to the summary and
/// footer (the data section intact).
struct Copy {
    name: String,
    edit: Edit,
    summary_only: bool,
}

fn write_copy(src: &[u8], edit: &Edit, path: &Path) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    match edit {
        Edit::Cut(n) => f.write_all(&src[..*n]).unwrap(),
        Edit::Flip(at, mask) => {
            f.write_all(&src[..*at]).unwrap();
            f.write_all(&[src[*at] ^ mask]).unwrap();
            f.write_all(&src[at + 1..]).unwrap();
        }
        Edit::Overwrite(at, with) => {
            let end = (at + with.len()).min(src.len());
            f.write_all(&src[..*at]).unwrap();
            f.write_all(&with[..end - at]).unwrap();
            f.write_all(&src[end..]).unwrap();
        }
    }
    f.flush().unwrap();
}

/// The corpus: at least 60 damaged copies of `bytes`, from `seed`.
fn corpus(bytes: &[u8], seed: u64) -> Vec<Copy> {
    let recs = records(bytes);
    let mut rng = SplitMix64::new(seed);
    let mut pick = |n: usize| (rng.next_u64() % n.max(1) as u64) as usize;
    let data_end = recs
        .iter()
        .find(|r| r.opcode == op::DATA_END)
        .map(|r| r.offset + r.len)
        .unwrap();
    let footer = recs
        .iter()
        .find(|r| r.opcode == op::FOOTER)
        .copied()
        .unwrap();
    let chunks: Vec<Rec> = recs
        .iter()
        .filter(|r| r.opcode == op::CHUNK)
        .copied()
        .collect();
    let mut out = Vec::new();
    let mut add = |name: String, edit: Edit| {
        let first = match &edit {
            Edit::Cut(n) => *n,
            Edit::Flip(at, _) | Edit::Overwrite(at, _) => *at,
        };
        out.push(Copy {
            name,
            edit,
            summary_only: first >= data_end,
        });
    };

    // Cuts inside every kind of record (the first of each kind, at a random point in it).
    let mut kinds_seen = Vec::new();
    for r in &recs {
        if kinds_seen.contains(&r.opcode) {
            continue;
        }
        kinds_seen.push(r.opcode);
        let at = r.offset + 1 + pick(r.len - 1);
        add(format!("cut-in-op{:02x}-at-{at}", r.opcode), Edit::Cut(at));
    }
    // More cuts in chunks: inside a header, in the data of random chunks, in the last one;
    // and at the edges: just the magic, the data section whole, inside the end magic.
    let c = chunks[1 + pick(chunks.len() - 2)];
    add("cut-in-chunk-header".into(), Edit::Cut(c.offset + 9 + 20));
    for _ in 0..3 {
        let c = chunks[pick(chunks.len())];
        let (_, (a, b)) = chunk_fields(bytes, c);
        add(
            format!("cut-in-chunk-data-{}", c.offset),
            Edit::Cut(a + pick(b - a)),
        );
    }
    let last = *chunks.last().unwrap();
    add(
        "cut-in-last-chunk".into(),
        Edit::Cut(last.offset + last.len / 2),
    );
    add("cut-after-magic".into(), Edit::Cut(8));
    add("cut-at-data-end".into(), Edit::Cut(data_end));
    add("cut-in-end-magic".into(), Edit::Cut(bytes.len() - 3));

    // Bit flips in chunk data.
    for _ in 0..10 {
        let c = chunks[pick(chunks.len())];
        let (_, (a, b)) = chunk_fields(bytes, c);
        let at = a + pick(b - a);
        add(
            format!("flip-chunk-data-{at}"),
            Edit::Flip(at, 1 << pick(8)),
        );
    }
    // Bit flips in every field of chunk headers (random chunks), and in the sizes: a low and
    // a high bit of each, and the declared uncompressed size made smaller (the hang it once caused).
    for _ in 0..2 {
        let c = chunks[pick(chunks.len())];
        let (fields, _) = chunk_fields(bytes, c);
        for (name, at, width) in fields {
            let at = at + pick(width);
            add(
                format!("flip-chunk-{}-{at}", name.replace(' ', "-")),
                Edit::Flip(at, 1 << pick(8)),
            );
        }
    }
    for c in [chunks[1], chunks[chunks.len() / 2]] {
        let (fields, _) = chunk_fields(bytes, c);
        for (name, at, _) in fields
            .into_iter()
            .filter(|f| f.0 == "uncompressed size" || f.0 == "compressed size")
        {
            add(
                format!("flip-{name}-high-bit-{at}"),
                Edit::Flip(at + 5, 0x01),
            );
            let size = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
            let top = 63 - size.leading_zeros() as usize;
            add(
                format!("flip-{name}-smaller-{at}"),
                Edit::Flip(at + top / 8, 1 << (top % 8)),
            );
        }
    }
    // Bit flips in the other records of the data section.
    for kind in [op::HEADER, op::MESSAGE_INDEX, op::METADATA, op::DATA_END] {
        let r = recs.iter().find(|r| r.opcode == kind).copied().unwrap();
        let at = r.offset + pick(r.len);
        add(
            format!("flip-op{kind:02x}-{at}"),
            Edit::Flip(at, 1 << pick(8)),
        );
    }
    add("flip-start-magic".into(), Edit::Flip(1, 0x20));
    // Bit flips in the summary (random records), the footer's fields and the end magic.
    for _ in 0..8 {
        let at = data_end + pick(footer.offset - data_end);
        add(format!("flip-summary-{at}"), Edit::Flip(at, 1 << pick(8)));
    }
    for (name, at) in [
        ("footer-summary-start", footer.offset + 9),
        ("footer-summary-offset-start", footer.offset + 17),
        ("footer-summary-crc", footer.offset + 25),
        ("footer-opcode", footer.offset),
        ("end-magic", bytes.len() - 5),
    ] {
        add(format!("flip-{name}"), Edit::Flip(at, 1 << pick(8)));
    }
    // 4 KiB overwrites with random bytes: chunk data, across a chunk boundary, the header,
    // the message indexes, across the data end, the summary, the end of the file.
    let noise = |n: usize| -> Vec<u8> {
        let mut r = SplitMix64::new(seed ^ n as u64);
        (0..4096).map(|_| r.next_u64() as u8).collect()
    };
    let mut overwrite_at = Vec::new();
    for _ in 0..4 {
        // The image chunks (the first and last hold a few kilobytes of header and outcome).
        let c = chunks[1 + pick(chunks.len() - 2)];
        let (_, (a, b)) = chunk_fields(bytes, c);
        overwrite_at.push(a + pick(b - a - 4096));
    }
    let c = chunks[1 + pick(chunks.len() - 2)];
    overwrite_at.push(c.offset + c.len - 2048);
    overwrite_at.push(8);
    let mi = recs.iter().find(|r| r.opcode == op::MESSAGE_INDEX).unwrap();
    overwrite_at.push(mi.offset);
    overwrite_at.push(data_end - 2048);
    overwrite_at.push(data_end + pick(footer.offset - data_end - 4096));
    overwrite_at.push(data_end + 10);
    overwrite_at.push(bytes.len() - 4096);
    for (k, at) in overwrite_at.into_iter().enumerate() {
        add(format!("overwrite-4k-{at}"), Edit::Overwrite(at, noise(k)));
    }
    out
}

#[test]
fn every_damaged_copy_is_an_error_row_or_scores_as_the_clean_trial_without_panic_or_hang() {
    let dir = tempfile::tempdir().unwrap();
    let clean = record_one(dir.path());
    let bytes = std::fs::read(&clean).unwrap();
    let copies = corpus(&bytes, 22);
    assert!(copies.len() >= 60, "only {} copies", copies.len());
    let kinds: Vec<u8> = records(&bytes).iter().map(|r| r.opcode).collect();
    for k in [
        op::HEADER,
        op::CHUNK,
        op::MESSAGE_INDEX,
        op::METADATA,
        op::DATA_END,
        op::SCHEMA,
        op::CHANNEL,
        op::STATISTICS,
        op::CHUNK_INDEX,
        op::METADATA_INDEX,
        op::SUMMARY_OFFSET,
        op::FOOTER,
    ] {
        assert!(
            kinds.contains(&k),
            "the trial has no record of opcode {k:#x} to cut"
        );
    }

    let batch_dir = dir.path().join("batch");
    let limit = Duration::from_secs(30);
    let mut reference: Option<BTreeMap<String, String>> = None;
    let (mut errors, mut same, mut longest) = (0, 0, Duration::ZERO);
    let mut problems = Vec::new();
    let score_fields = ["r_rot_turns", "p_fall", "reward", "success", "frame_count"];
    for (b, batch) in copies.chunks(10).enumerate() {
        std::fs::create_dir_all(&batch_dir).unwrap();
        let mut names = BTreeMap::new();
        for (k, c) in batch.iter().enumerate() {
            let path = batch_dir.join(format!("{b:02}-{k:02}.mcap"));
            write_copy(&bytes, &c.edit, &path);
            names.insert(path.display().to_string(), c);
        }
        if b == 0 {
            std::fs::copy(&clean, batch_dir.join("clean.mcap")).unwrap();
        }
        let table = dir.path().join(format!("scores-{b}.csv"));
        let mut cmd = Command::new(bin("softspin"));
        cmd.arg("score")
            .arg(&batch_dir)
            .arg("--out")
            .arg(&table)
            .args(["--no-cache", "--jobs", "2"]);
        let (o, took) = run_limited(&mut cmd, Duration::from_secs(120));
        longest = longest.max(took);
        let e = stderr(&o);
        assert!(!e.contains("panicked"), "batch {b} panicked:\n{e}");
        assert!(took < limit, "batch {b} took {took:?}:\n{e}");
        let rows = read_csv(&table);
        assert_eq!(rows.len(), names.len() + usize::from(b == 0), "{e}");
        let any_error = rows.iter().any(|r| !r["error"].is_empty());
        assert_eq!(
            o.status.code(),
            Some(if any_error { 1 } else { 0 }),
            "batch {b}: exit code vs error rows\n{e}"
        );
        if b == 0 {
            let r = rows
                .iter()
                .find(|r| r["path"].ends_with("clean.mcap"))
                .unwrap();
            assert!(r["error"].is_empty() && r["frame_count"] == "120", "{r:?}");
            reference = Some(r.clone());
        }
        let reference = reference.as_ref().unwrap();
        for row in &rows {
            let Some(copy) = names.get(&row["path"]) else {
                continue;
            };
            let failed = !row["error"].is_empty();
            let clean_score = score_fields.iter().all(|f| row[*f] == reference[*f]);
            match (failed, copy.summary_only) {
                (true, _) => {
                    errors += 1;
                    if !row["error"].contains(&row["path"]) {
                        problems.push(format!("{}: the error names no file: {row:?}", copy.name));
                    }
                }
                (false, true) if clean_score && row["damaged"].is_empty() => same += 1,
                _ => problems.push(format!(
                    "{} scored without an error and not as the clean trial: {row:?}",
                    copy.name
                )),
            }
        }
        // Every copy inspected too: no panic, no hang, damage in the data section reported.
        for (path, copy) in &names {
            let mut cmd = Command::new(bin("softspin"));
            cmd.arg("inspect").arg(path);
            let (o, took) = run_limited(&mut cmd, Duration::from_secs(120));
            longest = longest.max(took);
            let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
            if took > limit || text.contains("panicked") || !matches!(o.status.code(), Some(0 | 1))
            {
                problems.push(format!("inspect of {} ({took:?}): {text}", copy.name));
            }
            let reported = o.status.code() == Some(1) || text.contains("UNFINISHED");
            if !copy.summary_only && !reported {
                problems.push(format!(
                    "inspect of {} did not report its damage: {text}",
                    copy.name
                ));
            }
        }
        std::fs::remove_dir_all(&batch_dir).unwrap();
    }
    eprintln!(
        "damage corpus: {} copies, {errors} error rows, {same} scored as the clean trial (damage in the summary or footer only); longest run {longest:.2?}",
        copies.len()
    );
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    assert!(errors > 0 && same > 0);
}

#[test]
fn allow_damaged_scores_what_survived_of_a_cut_trial_and_marks_its_row() {
    let dir = tempfile::tempdir().unwrap();
    let clean = record_one(dir.path());
    let bytes = std::fs::read(&clean).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let table = dir.path().join("s.csv");
    // By default a cut trial is an error row.
    let o = score(&[&cut], &table, &["--no-cache"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let row = read_csv(&table).remove(0);
    assert!(
        row["error"].contains("cut.mcap is damaged") && row["error"].contains("cut"),
        "{row:?}"
    );
    assert!(row["reward"].is_empty(), "{row:?}");
    assert!(
        stderr(&o).contains("failed: ") && stderr(&o).contains("--allow-damaged"),
        "{}",
        stderr(&o)
    );
    // Asked for, what survived is scored and the row says where the file is damaged.
    let o = score(&[&cut], &table, &["--no-cache", "--allow-damaged"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let row = read_csv(&table).remove(0);
    assert!(row["error"].is_empty(), "{row:?}");
    assert!(!row["reward"].is_empty(), "{row:?}");
    let frames: u32 = row["frame_count"].parse().unwrap();
    assert!(frames > 10 && frames < 120, "{row:?}");
    assert!(row["damaged"].contains("cut"), "{row:?}");
    assert!(
        stderr(&o).contains("damaged (scored anyway)"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn inspect_names_the_chunk_that_fails_its_crc_after_one_flipped_bit() {
    let dir = tempfile::tempdir().unwrap();
    let clean = record_one(dir.path());
    let o = run("softspin", &["inspect", clean.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("complete (summary present)"), "{text}");
    assert!(text.contains("all pass"), "{text}");

    let bytes = std::fs::read(&clean).unwrap();
    let chunks: Vec<Rec> = records(&bytes)
        .into_iter()
        .filter(|r| r.opcode == op::CHUNK)
        .collect();
    // The third chunk holds images; one bit in the middle of its compressed data.
    let c = chunks[2];
    let (_, (a, b)) = chunk_fields(&bytes, c);
    let flipped = dir.path().join("flipped.mcap");
    write_copy(&bytes, &Edit::Flip((a + b) / 2, 0x04), &flipped);
    let o = run("softspin", &["inspect", flipped.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("DAMAGED"), "{text}");
    assert!(!text.contains("complete"), "{text}");
    assert!(
        text.contains(&format!("chunk 3 at offset {}: fails its CRC", c.offset)),
        "{text}"
    );
    assert!(text.contains("1 fail"), "{text}");
    assert!(stderr(&o).contains("flipped.mcap"), "{}", stderr(&o));
}

#[test]
fn a_cache_entry_with_a_changed_byte_is_recomputed_rewritten_and_noted() {
    let dir = tempfile::tempdir().unwrap();
    let clean = record_one(dir.path());
    let cache = dir.path().join("cache");
    let args = |out: &Path| -> Vec<String> {
        vec![
            "--cache".into(),
            cache.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    let first = dir.path().join("first.csv");
    let o = TestCommand::new("softspin")
        .arg("score")
        .arg(&clean)
        .args(args(&first))
        .assert_ok();
    assert!(
        stderr(&o).contains("1 segmented, 0 from cache"),
        "{}",
        stderr(&o)
    );
    let entries: Vec<PathBuf> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "seg"))
        .collect();
    assert_eq!(entries.len(), 1);
    let entry = &entries[0];
    let good = std::fs::read(entry).unwrap();
    // Bytes at the start, in the header, in a frame's depth values, and at the end.
    for at in [3, 40, good.len() / 2, good.len() - 1] {
        let mut bad = good.clone();
        bad[at] ^= 0x01;
        std::fs::write(entry, &bad).unwrap();
        let again = dir.path().join(format!("again-{at}.csv"));
        let o = TestCommand::new("softspin")
            .arg("score")
            .arg(&clean)
            .args(args(&again))
            .assert_ok();
        let e = stderr(&o);
        assert!(
            e.contains("note: ") && e.contains("is damaged") && e.contains("computing it again"),
            "byte {at}: {e}"
        );
        assert!(e.contains("1 segmented, 0 from cache"), "byte {at}: {e}");
        assert_eq!(
            std::fs::read_to_string(&again).unwrap(),
            std::fs::read_to_string(&first).unwrap(),
            "byte {at}: the result differs from the clean one"
        );
        assert_eq!(
            std::fs::read(entry).unwrap(),
            good,
            "byte {at}: not rewritten"
        );
    }
    // The rewritten entry is a hit again.
    let last = dir.path().join("last.csv");
    let o = TestCommand::new("softspin")
        .arg("score")
        .arg(&clean)
        .args(args(&last))
        .assert_ok();
    assert!(
        stderr(&o).contains("0 segmented, 1 from cache"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("note:"), "{}", stderr(&o));
}
