//! A trial's view drawn from `softspin score`'s segment cache, its frames streamed from the
//! file one at a time: the same entities and values as a trial scored here, with the memory
//! of one frame rather than of the whole trial (what the live view sends while a campaign
//! runs beside it).

use std::collections::HashMap;
use std::path::Path;

use rerun::RecordingStream;

use super::VizError;
use super::topics::TrialTopics;
use super::trial::{
    TrialView, log_image, log_layout, log_markers, log_scalars, log_segmented, log_summary,
    log_topics, trial_id,
};
use crate::score::config::ScoreConfig;
use crate::score::markers::find_prompt_frame;
use crate::score::pipeline::Accumulator;
use crate::score::segmented::SegmentedFrame;
use softspin_trial::Trial;

/// How often the file's pages already read are given back while its frames stream.
const RELEASE_EVERY_FRAMES: usize = 8;

/// The trial and what it is drawn with.
pub(super) struct Cached<'a> {
    /// The trial file.
    pub path: &'a Path,
    /// It, opened (its frames not yet read).
    pub trial: &'a Trial,
    /// Its other topics.
    pub topics: &'a TrialTopics,
    /// The scoring settings.
    pub config: &'a ScoreConfig,
    /// Images, masks and clouds of every `frame_every`-th frame only.
    pub frame_every: u32,
}

/// Logs the trial from its cached segmentation `segs` (the frames from the prompt frame on):
/// the geometry and plots from the segmentation, then the images frame by frame as the file
/// is read.
pub(super) fn log_cached(
    rec: &RecordingStream,
    c: &Cached<'_>,
    segs: Vec<SegmentedFrame>,
) -> Result<TrialView, VizError> {
    let k = c.trial.calibration;
    log_layout(rec, &k, c.topics, c.config)?;
    let prompt_frame = segs.first().map(|s| s.index);
    let scored_frames = segs.len();
    let mut acc = Accumulator::new(k, c.config);
    let mut times_ns = Vec::with_capacity(segs.len());
    for seg in &segs {
        let geometry = acc.push(seg);
        times_ns.push(seg.time_ns);
        if seg.index.is_multiple_of(c.frame_every) {
            log_segmented(rec, &k, seg, &geometry)?;
        }
    }
    drop(segs);
    let score = acc.finish();
    log_scalars(rec, &score.rows, &times_ns, c.config)?;

    let mut frame_of_time: HashMap<u64, u32> = HashMap::new();
    let mut frames = 0_usize;
    c.trial.for_each_frame(&mut |f| -> Result<(), VizError> {
        frame_of_time.insert(f.time_ns, f.index);
        frames += 1;
        if Some(f.index) == prompt_frame
            && let Ok(p) = find_prompt_frame(std::slice::from_ref(&f), k.width, k.height, 1)
        {
            log_markers(rec, &f, &p.markers);
        }
        if f.index.is_multiple_of(c.frame_every) {
            log_image(rec, &k, f)?;
        }
        // The file is read once, beside the campaign's own reading of others.
        if frames.is_multiple_of(RELEASE_EVERY_FRAMES) {
            c.trial.release_read_pages();
        }
        Ok(())
    })?;
    c.trial.release_read_pages();
    log_topics(rec, c.topics, &k, &frame_of_time)?;
    // The cache is keyed by the file's content, so its frames are the file's from the prompt
    // frame on; anything else is said rather than shown as the trial's score.
    let covers = prompt_frame.is_some_and(|p| p as usize + scored_frames == frames);
    let view = TrialView {
        trial_id: trial_id(c.path, c.trial),
        frames,
        reward: covers.then_some(score.terms.reward),
        success: covers.then_some(score.terms.success),
        score_error: (!covers).then(|| {
            format!(
                "the segment cache holds {scored_frames} frames from frame {} but the file has \
                 {frames}; run `softspin score` on it again",
                prompt_frame.unwrap_or(0)
            )
        }),
        has_truth: c.topics.has_truth(),
        masks_from_cache: true,
    };
    log_summary(
        rec,
        c.path,
        c.trial,
        &view,
        covers.then_some(&score.terms),
        c.topics,
        c.config,
    )?;
    Ok(view)
}
