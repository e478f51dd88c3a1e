//! The person at a real rig: told what to do at each reset ("place pen2 in the slot with the
//! red marker to the left, then press Enter") and waited for, with a timeout; asked yes/no
//! questions (the paper's human success label). `auto` is an automatic fixture (tests, a
//! dry run): each instruction is printed and the run goes on at once.
//!
//! Prompts go to standard error (standard output stays for data); answers are read from
//! standard input on a thread of their own, so a wait can time out.

use std::io::BufRead;
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::Duration;

/// How the operator answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorMode {
    /// A person at the terminal: each prompt waits for a line on standard input.
    Prompt,
    /// No one: each prompt is printed and answered at once (Enter; "yes" to questions).
    Auto,
}

/// Why the operator gave no answer.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// No line within the timeout.
    #[error("no answer within {} s to \"{prompt}\"", timeout.as_secs_f64())]
    Timeout {
        /// The prompt.
        prompt: String,
        /// How long it waited.
        timeout: Duration,
    },
    /// Standard input ended (not a terminal, or closed): nobody can answer.
    #[error(
        "standard input closed while waiting for \"{prompt}\"; run at a terminal, or pass \
         --operator auto for an unattended fixture"
    )]
    Closed {
        /// The prompt.
        prompt: String,
    },
}

/// The operator of one run.
#[derive(Debug)]
pub struct Operator {
    mode: OperatorMode,
    timeout: Duration,
    lines: Option<Receiver<Option<String>>>,
}

impl Operator {
    /// An operator answering in `mode`, each wait at most `timeout`.
    pub fn new(mode: OperatorMode, timeout: Duration) -> Operator {
        Operator {
            mode,
            timeout,
            lines: None,
        }
    }

    /// How it answers.
    pub fn mode(&self) -> OperatorMode {
        self.mode
    }

    /// The next line of standard input (`None` at its end), within the timeout.
    fn read_line(&mut self, prompt: &str) -> Result<String, OperatorError> {
        let lines = self.lines.get_or_insert_with(|| {
            let (send, receive) = channel();
            // Reads for the rest of the process: a line typed while nobody waits is kept
            // for the next prompt, as a terminal would.
            std::thread::spawn(move || {
                for line in std::io::stdin().lock().lines() {
                    if send.send(line.ok()).is_err() {
                        return;
                    }
                }
                let _ = send.send(None);
            });
            receive
        });
        match lines.recv_timeout(self.timeout) {
            Ok(Some(line)) => Ok(line),
            Ok(None) | Err(RecvTimeoutError::Disconnected) => Err(OperatorError::Closed {
                prompt: prompt.to_owned(),
            }),
            Err(RecvTimeoutError::Timeout) => Err(OperatorError::Timeout {
                prompt: prompt.to_owned(),
                timeout: self.timeout,
            }),
        }
    }

    /// Tells the operator to do `instruction` and waits for Enter.
    pub fn wait_for(&mut self, instruction: &str) -> Result<(), OperatorError> {
        match self.mode {
            OperatorMode::Auto => {
                eprintln!("operator: {instruction} (--operator auto: going on)");
                Ok(())
            }
            OperatorMode::Prompt => {
                eprintln!("operator: {instruction}, then press Enter");
                self.read_line(instruction).map(|_| ())
            }
        }
    }

    /// Asks `question`, answered `y` or `n` (asked again on anything else); `auto` answers
    /// `None` (no human label).
    pub fn ask_yes_no(&mut self, question: &str) -> Result<Option<bool>, OperatorError> {
        if self.mode == OperatorMode::Auto {
            eprintln!("operator: {question} [y/n] (--operator auto: no answer recorded)");
            return Ok(None);
        }
        loop {
            eprintln!("operator: {question} [y/n]");
            match self
                .read_line(question)?
                .trim()
                .to_ascii_lowercase()
                .as_str()
            {
                "y" | "yes" => return Ok(Some(true)),
                "n" | "no" => return Ok(Some(false)),
                _ => eprintln!("operator: please answer y or n"),
            }
        }
    }
}

/// The campaign name of bring-up trials (`softspin-record init-plan --campaign bring-up`):
/// their operator is told what `softspin calibrate` needs of them.
pub const BRING_UP_CAMPAIGN: &str = "bring-up";

/// What a bring-up trial's operator must do for `softspin calibrate`, after the reset.
pub const BRING_UP_INSTRUCTION: &str = "bring-up trial for `softspin calibrate`: after the \
     grasp do not touch the object while it is held still (half a second, until the spin); if \
     the spin neither turns it nor drops it, spin it once by hand or let it drop";

/// What the operator does before a trial on a rig whose arm takes the object from the slot.
pub fn slot_instruction(object: &str, trial: &str) -> String {
    format!("trial {trial}: place {object} in the slot with the red marker to the left")
}
