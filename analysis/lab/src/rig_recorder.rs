//! Recording a plan on a real rig from the offline side: `softspin-record run --rig RIG.toml`
//! as a child process. The real-time path (drivers, the trial clock, the emergency stop) stays
//! in its own small process, so the learning loop never links a driver and a crash of the
//! analysis cannot leave the arm moving; the child's stop rules hold on every exit, and the
//! child stops the arm and turns torque off when this process dies (`SOFTSPIN_PARENT_PID`).

use std::path::{Path, PathBuf};
use std::process::Command;

use softspin_recorder::child_recorder::{FAULT_JOURNAL, PARENT_PID_ENV, RECORDER_LOCK};
use softspin_schemas::held_lock::holder_of;
use softspin_schemas::plan::Plan;

/// How long a new recording waits for a recorder still running in its folder to end.
pub const RECORDER_GONE_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

/// Why recording on the real rig failed.
#[derive(Debug, thiserror::Error)]
pub enum RigRecordError {
    /// `softspin-record` was not found.
    #[error(
        "cannot find the recorder {}: build it (cargo build --release -p softspin-record) or \
         name it with SOFTSPIN_RECORD=/path/to/softspin-record",
        program.display()
    )]
    NoRecorder {
        /// Where it was looked for.
        program: PathBuf,
    },
    /// The trials folder could not be made.
    #[error("cannot create the trials folder {}: {source}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// What failed.
        #[source]
        source: std::io::Error,
    },
    /// A recorder is still running in the trials folder (started by another loop, or one
    /// that outlived its loop and did not stop).
    #[error(
        "a recorder is still running in {}: {holder}; stop it (its arm stops and its torque \
         goes off on SIGTERM), then run this again",
        out.display()
    )]
    StillRecording {
        /// The trials folder.
        out: PathBuf,
        /// Who holds the folder's lock.
        holder: String,
    },
    /// The plan could not be handed over.
    #[error("cannot write the plan for the recorder: {source}")]
    Plan {
        /// What failed.
        #[source]
        source: softspin_schemas::plan::PlanError,
    },
    /// The recorder could not be started.
    #[error("cannot start the recorder {}: {source}", program.display())]
    Spawn {
        /// The program.
        program: PathBuf,
        /// What failed.
        #[source]
        source: std::io::Error,
    },
    /// The recorder stopped with an error (it has said why on standard error, and kept the
    /// unfinished trial).
    #[error(
        "recording {} on rig {} stopped ({status}); the recorder's message is above. Finished \
         trials are kept: run the same command again to go on",
        out.display(),
        rig.display()
    )]
    Failed {
        /// The rig file.
        rig: PathBuf,
        /// The trials folder.
        out: PathBuf,
        /// How it ended.
        status: std::process::ExitStatus,
    },
}

/// Records plans on the rig a rig file describes, through `softspin-record`.
#[derive(Debug, Clone)]
pub struct RigRecorder {
    program: PathBuf,
    rig_file: PathBuf,
    operator: String,
    operator_timeout_s: f64,
    seed: u64,
}

impl RigRecorder {
    /// The recorder beside this executable (or `SOFTSPIN_RECORD`), for `rig_file`;
    /// `operator` is `prompt` or `auto` (see `softspin-record run --help`).
    pub fn new(
        rig_file: &Path,
        operator: &str,
        operator_timeout_s: f64,
        seed: u64,
    ) -> Result<RigRecorder, RigRecordError> {
        let program = match std::env::var_os("SOFTSPIN_RECORD") {
            Some(p) => PathBuf::from(p),
            None => std::env::current_exe()
                .ok()
                .and_then(|exe| exe.parent().map(|d| d.join("softspin-record")))
                .unwrap_or_else(|| PathBuf::from("softspin-record")),
        };
        if !program.is_file() {
            return Err(RigRecordError::NoRecorder { program });
        }
        Ok(RigRecorder {
            program,
            rig_file: rig_file.to_path_buf(),
            operator: operator.to_owned(),
            operator_timeout_s,
            seed,
        })
    }

    /// The rig file.
    pub fn rig_file(&self) -> &Path {
        &self.rig_file
    }

    /// `softspin-record stop --rig RIG.toml`: torque off and the arm stopped, after a recorder
    /// died without doing it. What it says goes to this process's standard error.
    pub fn stop_rig(&self) {
        eprintln!(
            "the recorder was killed before it could stop the rig: stopping it (softspin-record \
             stop --rig {})",
            self.rig_file.display()
        );
        match Command::new(&self.program)
            .arg("stop")
            .arg("--rig")
            .arg(&self.rig_file)
            .status()
        {
            Ok(s) if s.success() => {}
            Ok(s) => eprintln!(
                "warning: softspin-record stop ended with {s}: check the rig (torque, arm)"
            ),
            Err(e) => eprintln!(
                "warning: cannot run {} stop: {e}: check the rig (torque, arm)",
                self.program.display()
            ),
        }
    }

    /// Records `plan` into `out` (finished trials there are skipped by the recorder). The
    /// plan is handed over as `out/.plan.json`; the child shares this terminal, so the
    /// operator's prompts and answers go straight to it. `extra` are further arguments of
    /// `softspin-record run` (e.g. `--ask-success`).
    pub fn record(&self, plan: &Plan, out: &Path, extra: &[&str]) -> Result<(), RigRecordError> {
        std::fs::create_dir_all(out).map_err(|source| RigRecordError::Folder {
            path: out.to_path_buf(),
            source,
        })?;
        // A recorder an earlier run of this loop started may still be stopping (it stops the
        // arm and turns torque off within 200 ms of its parent's death): wait for it, briefly.
        let folder_lock = out.join(RECORDER_LOCK);
        let deadline = std::time::Instant::now() + RECORDER_GONE_WAIT;
        while let Some(holder) = holder_of(&folder_lock) {
            if std::time::Instant::now() >= deadline {
                return Err(RigRecordError::StillRecording {
                    out: out.to_path_buf(),
                    holder: holder.to_string(),
                });
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        let plan_path = out.join(".plan.json");
        plan.save(&plan_path)
            .map_err(|source| RigRecordError::Plan { source })?;
        let status = Command::new(&self.program)
            .arg("run")
            .arg("--rig")
            .arg(&self.rig_file)
            .arg("--object")
            .arg(&plan.object)
            .arg("--plan")
            .arg(&plan_path)
            .arg("--out")
            .arg(out)
            .arg("--seed")
            .arg(self.seed.to_string())
            .arg("--operator")
            .arg(&self.operator)
            .arg("--operator-timeout-s")
            .arg(self.operator_timeout_s.to_string())
            .args(extra)
            // The recorder dies with this process, however it dies (it watches this pid and
            // stops the arm and turns torque off when it is gone).
            .env(PARENT_PID_ENV, std::process::id().to_string())
            .status()
            .map_err(|source| RigRecordError::Spawn {
                program: self.program.clone(),
                source,
            })?;
        if status.success() {
            Ok(())
        } else {
            // Killed by a signal it could not catch (SIGKILL, the OOM killer): it could neither
            // stop the rig nor name the fault in its trial, so this process does both. (On
            // SIGINT and SIGTERM it did both itself, then ended by the signal.)
            if let Some(signal) = std::os::unix::process::ExitStatusExt::signal(&status)
                && signal != libc_signal::SIGINT
                && signal != libc_signal::SIGTERM
            {
                self.stop_rig();
                note_killed_recorder(out, signal);
            }
            Err(RigRecordError::Failed {
                rig: self.rig_file.clone(),
                out: out.to_path_buf(),
                status,
            })
        }
    }
}

/// Signal numbers on Linux (no libc crate for two constants).
mod libc_signal {
    pub const SIGINT: i32 = 2;
    pub const SIGTERM: i32 = 15;
}

/// Names, in `out`'s [`FAULT_JOURNAL`], the fault of the trial a recorder killed by `signal`
/// was writing (the newest `NAME.mcap.partial` there): its file is cut and says nothing itself.
fn note_killed_recorder(out: &Path, signal: i32) {
    let newest = std::fs::read_dir(out)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let trial = name.strip_suffix(".mcap.partial")?.to_owned();
            let modified = e.metadata().and_then(|m| m.modified()).ok()?;
            Some((modified, trial, name))
        })
        .max();
    let Some((_, trial, file)) = newest else {
        return;
    };
    let unix_time_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let line = serde_json::json!({
        "trial": trial,
        "file": file,
        "fault": format!(
            "softspin-record was killed by signal {signal} while recording this trial (it could \
             not stop the rig or close its file); the loop stopped the rig with softspin-record stop"
        ),
        "unix_time_s": unix_time_s,
    });
    let path = out.join(FAULT_JOURNAL);
    let appended = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| {
            use std::io::Write;
            // One write of one line: appends from different runs never interleave.
            f.write_all(format!("{line}\n").as_bytes())?;
            f.sync_all()
        });
    if let Err(e) = appended {
        eprintln!(
            "warning: cannot note the fault of trial {trial} in {}: {e}",
            path.display()
        );
    }
}

/// The file in a campaign folder that says which real rig recorded it
/// (`{"rig_file": "RIG.toml"}`); absent for a campaign on the simulated rig.
pub const RECORDED_ON: &str = "recorded_on.json";

/// The rig file named in `campaign`'s [`RECORDED_ON`], if there is one.
pub fn recorded_on(campaign: &Path) -> Option<PathBuf> {
    let text = std::fs::read_to_string(campaign.join(RECORDED_ON)).ok()?;
    let value: serde_json::Value = serde_json::from_str(&text).ok()?;
    value
        .get("rig_file")
        .and_then(|v| v.as_str())
        .map(PathBuf::from)
}

/// Notes in `campaign` that `rig_file` records it (atomically; kept when already there).
pub fn mark_campaign(campaign: &Path, rig_file: &Path) -> std::io::Result<()> {
    if recorded_on(campaign).is_some() {
        return Ok(());
    }
    std::fs::create_dir_all(campaign)?;
    let text = serde_json::json!({ "rig_file": rig_file.display().to_string() }).to_string();
    softspin_schemas::atomic_file::write_atomically(&campaign.join(RECORDED_ON), text.as_bytes())
}
