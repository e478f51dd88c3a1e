//! The communication watchdog: per-servo streaks of missed, corrupted and error replies over
//! the state reads, and the first fault they add up to. An alert bit is a fault at once.

use crate::hand::error::HandFault;
use crate::hand::state_read::ReplyOutcome;
use crate::rig_file::WatchdogConfig;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Streaks {
    silent: u32,
    bad_crc: u32,
    status_error: u32,
}

/// What a read's outcomes call for.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Carry on.
    Healthy,
    /// A servo raised its alert bit: read its hardware error status, then stop.
    Alert {
        /// Bus id.
        id: u8,
    },
    /// Stop with this fault.
    Fault(HandFault),
}

/// Streak counters for the hand's servos.
#[derive(Debug, Clone)]
pub struct Watchdog {
    config: WatchdogConfig,
    ids: Vec<u8>,
    streaks: Vec<Streaks>,
}

impl Watchdog {
    /// A watchdog over `ids` (in the order state reads list them).
    pub fn new(config: WatchdogConfig, ids: &[u8]) -> Self {
        Watchdog {
            config,
            ids: ids.to_vec(),
            streaks: vec![Streaks::default(); ids.len()],
        }
    }

    /// Whether some servo has a streak started but not yet at its threshold (the next read
    /// should then follow at once to confirm or clear it).
    pub fn streak_open(&self) -> bool {
        !self.open_streaks().is_empty()
    }

    /// Indices (in the ids' order) of the servos with a streak started.
    pub fn open_streaks(&self) -> Vec<usize> {
        (0..self.streaks.len())
            .filter(|&i| self.streaks[i] != Streaks::default())
            .collect()
    }

    /// Counts one read's outcomes (one per id) and says whether to stop: the first servo's
    /// verdict that is not healthy, in the ids' order.
    pub fn observe(&mut self, outcomes: &[ReplyOutcome]) -> Verdict {
        let mut verdict = Verdict::Healthy;
        for (index, outcome) in outcomes.iter().enumerate() {
            let v = self.observe_one(index, outcome);
            if verdict == Verdict::Healthy {
                verdict = v;
            }
        }
        verdict
    }

    /// Counts one reply of the servo at `index` (a state read's part, or a confirming read
    /// of that servo alone).
    pub fn observe_one(&mut self, index: usize, outcome: &ReplyOutcome) -> Verdict {
        let (Some(&id), Some(streak)) = (self.ids.get(index), self.streaks.get_mut(index)) else {
            return Verdict::Healthy;
        };
        let c = &self.config;
        match outcome {
            ReplyOutcome::Data { alert, .. } => {
                *streak = Streaks::default();
                if *alert {
                    return Verdict::Alert { id };
                }
                Verdict::Healthy
            }
            ReplyOutcome::Silent => {
                *streak = Streaks {
                    silent: streak.silent + 1,
                    ..Streaks::default()
                };
                if streak.silent >= c.silent_reads {
                    return Verdict::Fault(HandFault::Silent {
                        id,
                        reads: streak.silent,
                    });
                }
                Verdict::Healthy
            }
            ReplyOutcome::BadCrc => {
                *streak = Streaks {
                    bad_crc: streak.bad_crc + 1,
                    ..Streaks::default()
                };
                if streak.bad_crc >= c.crc_error_streak {
                    return Verdict::Fault(HandFault::CrcStreak {
                        id,
                        replies: streak.bad_crc,
                    });
                }
                Verdict::Healthy
            }
            ReplyOutcome::StatusError { raw } => {
                *streak = Streaks {
                    status_error: streak.status_error + 1,
                    ..Streaks::default()
                };
                if raw & 0x80 != 0 {
                    return Verdict::Alert { id };
                }
                if streak.status_error >= c.error_reply_streak {
                    return Verdict::Fault(HandFault::ErrorReplies {
                        id,
                        error_number: raw & 0x7F,
                        replies: streak.status_error,
                    });
                }
                Verdict::Healthy
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok() -> ReplyOutcome {
        ReplyOutcome::Data {
            alert: false,
            bytes: vec![0; 10],
        }
    }

    #[test]
    fn streaks_reset_on_a_good_reply_and_trip_at_the_threshold() {
        let two = WatchdogConfig {
            silent_reads: 2,
            ..WatchdogConfig::default()
        };
        let mut w = Watchdog::new(two, &[0, 1]);
        assert_eq!(w.observe(&[ok(), ReplyOutcome::Silent]), Verdict::Healthy);
        assert!(w.streak_open());
        assert_eq!(w.observe(&[ok(), ok()]), Verdict::Healthy);
        assert!(!w.streak_open());
        assert_eq!(w.observe(&[ok(), ReplyOutcome::Silent]), Verdict::Healthy);
        assert_eq!(
            w.observe(&[ok(), ReplyOutcome::Silent]),
            Verdict::Fault(HandFault::Silent { id: 1, reads: 2 })
        );
        let mut w = Watchdog::new(WatchdogConfig::default(), &[0, 1]);
        w.observe(&[ReplyOutcome::BadCrc, ok()]);
        assert_eq!(
            w.observe(&[ReplyOutcome::BadCrc, ok()]),
            Verdict::Fault(HandFault::CrcStreak { id: 0, replies: 2 })
        );
        let mut w = Watchdog::new(WatchdogConfig::default(), &[0, 1]);
        w.observe(&[ok(), ReplyOutcome::StatusError { raw: 1 }]);
        assert_eq!(
            w.observe(&[ok(), ReplyOutcome::StatusError { raw: 1 }]),
            Verdict::Fault(HandFault::ErrorReplies {
                id: 1,
                error_number: 1,
                replies: 2
            })
        );
    }

    #[test]
    fn an_alert_stops_at_once() {
        let mut w = Watchdog::new(WatchdogConfig::default(), &[4, 5]);
        let alert = ReplyOutcome::Data {
            alert: true,
            bytes: vec![0; 10],
        };
        assert_eq!(w.observe(&[ok(), alert]), Verdict::Alert { id: 5 });
        assert_eq!(
            w.observe(&[ReplyOutcome::StatusError { raw: 0x81 }, ok()]),
            Verdict::Alert { id: 4 }
        );
    }
}
