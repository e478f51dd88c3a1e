//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A binary of the workspace, built next to this test executable (or in `SOFTSPIN_BIN_DIR`,
/// to run the suite against other builds, e.g. the binaries from before a change).
pub fn bin(name: &str) -> PathBuf {
    let dir = match std::env::var_os("SOFTSPIN_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let exe = std::env::current_exe().unwrap();
            exe.parent().unwrap().parent().unwrap().to_path_buf()
        }
    };
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} not found: build the binaries first (`cargo build --release --bins`, as scripts/test.sh does)",
        path.display()
    );
    path
}

/// Runs a binary with arguments and returns its output.
pub fn run(name: &str, args: &[&str]) -> Output {
    TestCommand::new(name).args(args).output()
}

/// One run of a workspace binary, built up like `std::process::Command` (ripgrep's pattern):
/// `TestCommand::new("softspin").args([...]).assert_ok()`. Failures print the command line and
/// its standard error.
pub struct TestCommand {
    cmd: Command,
}

impl TestCommand {
    /// A command running the workspace binary `name`.
    pub fn new(name: &str) -> TestCommand {
        TestCommand {
            cmd: Command::new(bin(name)),
        }
    }

    /// Adds one argument.
    pub fn arg(&mut self, arg: impl AsRef<std::ffi::OsStr>) -> &mut TestCommand {
        self.cmd.arg(arg);
        self
    }

    /// Adds arguments.
    pub fn args<I, S>(&mut self, args: I) -> &mut TestCommand
    where
        I: IntoIterator<Item = S>,
        S: AsRef<std::ffi::OsStr>,
    {
        self.cmd.args(args);
        self
    }

    /// Sets an environment variable of the command.
    #[allow(dead_code)] // the `realtime` binary's tests use it; this file is in both
    pub fn env(
        &mut self,
        key: impl AsRef<std::ffi::OsStr>,
        value: impl AsRef<std::ffi::OsStr>,
    ) -> &mut TestCommand {
        self.cmd.env(key, value);
        self
    }

    /// Runs it to completion.
    pub fn output(&mut self) -> Output {
        self.cmd.output().unwrap()
    }

    /// Runs it and asserts it succeeded.
    pub fn assert_ok(&mut self) -> Output {
        let o = self.output();
        assert!(
            o.status.success(),
            "{:?} failed ({}):\n{}",
            self.cmd,
            o.status,
            stderr(&o)
        );
        o
    }

    /// Runs it and asserts it failed with exit code 1.
    pub fn assert_fails(&mut self) -> Output {
        let o = self.output();
        assert_eq!(
            o.status.code(),
            Some(1),
            "{:?} should have failed with exit 1:\n{}",
            self.cmd,
            stderr(&o)
        );
        o
    }
}

/// `softspin-record run` of `plan` on the simulated rig into `out` with `seed`, asserted to
/// succeed. With the ideal camera: the tests using it are about what follows the recording,
/// and it renders in a third of a D435's time (the D435's tests ask for it by name).
pub fn record(object: &str, plan: &Path, out: &Path, seed: u64) -> Output {
    TestCommand::new("softspin-record")
        .arg("run")
        .args(["--camera", "ideal"])
        .args(["--object", object])
        .arg("--plan")
        .arg(plan)
        .arg("--out")
        .arg(out)
        .args(["--seed", &seed.to_string()])
        .assert_ok()
}

/// `softspin score` of `paths` into `out` (plus `extra` options), returning its output.
pub fn score(paths: &[&Path], out: &Path, extra: &[&str]) -> Output {
    TestCommand::new("softspin")
        .arg("score")
        .args(paths)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
}

/// Standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The project's Python (in `.venv`, made by `scripts/setup.sh`).
pub fn venv_python() -> PathBuf {
    let p = workspace_root().join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} not found: run scripts/setup.sh first",
        p.display()
    );
    p
}

/// Writes a plan file with the given candidates `(id, servo deltas, d, g)`.
pub fn write_plan(path: &Path, object: &str, candidates: &[(&str, [f64; 6], f64, f64)]) {
    let cands: Vec<serde_json::Value> = candidates
        .iter()
        .map(|(id, s, d, g)| {
            serde_json::json!({
                "id": id,
                "action": {"servo_deltas_deg": s, "catch_delay_secs": d, "grasp_offset_mm": g}
            })
        })
        .collect();
    let plan = serde_json::json!({
        "campaign": "test", "generation": 0, "object": object, "space": "full",
        "candidates": cands,
    });
    std::fs::write(path, serde_json::to_string_pretty(&plan).unwrap()).unwrap();
}

/// Every message of an MCAP file as (topic, log time, payload), in file order.
pub fn messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let mut file = softspin_trial::TrialFile::open(path).unwrap();
    let mut out = Vec::new();
    file.for_each_message(None, &mut |m| {
        out.push((m.topic.to_string(), m.log_time_ns, m.data.to_vec()));
        Ok::<(), softspin_trial::ReadError>(())
    })
    .unwrap();
    out
}

/// A spin that the simulated rig's pen 1 completes (see sim_search for how such actions are
/// found).
pub const GOOD_PEN1: ([f64; 6], f64, f64) = ([-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0);

/// The venv's Rerun CLI (rerun-sdk, the SDK's version).
pub fn rerun_cli() -> PathBuf {
    let p = workspace_root().join(".venv/bin/rerun");
    assert!(
        p.exists(),
        "{} not found: run scripts/setup.sh (it installs rerun-sdk)",
        p.display()
    );
    p
}

/// A port nothing listens on now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The gRPC address of a viewer on `port` of this machine.
pub fn viewer_url(port: u16) -> String {
    format!("rerun+http://127.0.0.1:{port}/proxy")
}

/// `rerun --test-receive` on `port` (exits 0 once it received a stream and the sender went
/// quiet, 1 if nothing came), once it listens. In its own process group: `.venv/bin/rerun` is
/// a Python launcher whose child is the viewer, so both are stopped together by a signal to
/// the group.
pub fn rerun_receiver(port: u16) -> std::process::Child {
    use std::os::unix::process::CommandExt as _;
    let child = Command::new(rerun_cli())
        .process_group(0)
        .args([
            "--bind",
            "127.0.0.1",
            "--port",
            &port.to_string(),
            "--test-receive",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            std::time::Instant::now() < deadline,
            "rerun never listened on {port}"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    child
}
