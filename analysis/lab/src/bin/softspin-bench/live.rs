//! `live [GENERATIONS] [POPSIZE]`: the peak resident memory and the time of `softspin
//! campaign` on the simulated rig with `--live` (streaming to a Rerun gRPC server from the
//! venv, `rerun --serve-grpc`) against the same campaign without, side by side in one run.

use std::os::unix::process::CommandExt as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `softspin campaign` with `extra`, polling its peak resident memory (`VmHWM`).
fn measured_campaign(
    out: &Path,
    generations: u64,
    popsize: u64,
    extra: &[&str],
) -> anyhow::Result<(f64, f64)> {
    let exe = std::env::current_exe()?;
    let softspin = exe.with_file_name("softspin");
    let t = Instant::now();
    let mut child = Command::new(&softspin)
        .args([
            "campaign", "--rig", "sim", "--object", "pen1", "--jobs", "2", "--seed", "9",
        ])
        .args([
            "--generations",
            &generations.to_string(),
            "--popsize",
            &popsize.to_string(),
        ])
        .arg("--out")
        .arg(out)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let status_path = format!("/proc/{}/status", child.id());
    let mut peak_kb: f64 = 0.0;
    loop {
        if let Some(kb) = std::fs::read_to_string(&status_path)
            .ok()
            .and_then(|s| crate::score::vm_hwm_kb(&s))
        {
            peak_kb = peak_kb.max(kb);
        }
        if let Some(status) = child.try_wait()? {
            anyhow::ensure!(
                status.success(),
                "softspin campaign {extra:?} failed ({status})"
            );
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok((peak_kb / 1024.0, t.elapsed().as_secs_f64()))
}

pub fn live_bench() -> anyhow::Result<()> {
    let generations: u64 = crate::number_arg(2, "GENERATIONS", 5)?;
    let popsize: u64 = crate::number_arg(3, "POPSIZE", 4)?;
    let dir = std::env::temp_dir().join(format!("softspin-live-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    // Its own process group: `.venv/bin/rerun` is a Python launcher whose child is the server,
    // and both are stopped at the end.
    let mut server = Command::new(".venv/bin/rerun")
        .process_group(0)
        .args([
            "--bind",
            "127.0.0.1",
            "--port",
            &port.to_string(),
            "--serve-grpc",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| anyhow::anyhow!("cannot run .venv/bin/rerun (run scripts/setup.sh): {e}"))?;
    let result = (|| -> anyhow::Result<()> {
        let url = format!("rerun+http://127.0.0.1:{port}/proxy");
        let (plain_mb, plain_s) =
            measured_campaign(&dir.join("plain").join("pen1"), generations, popsize, &[])?;
        let (live_mb, live_s) = measured_campaign(
            &dir.join("live").join("pen1"),
            generations,
            popsize,
            &["--live", &url],
        )?;
        let file_mb = std::fs::metadata(dir.join("live").join("pen1").join("live.rrd"))
            .map_or(f64::NAN, |m| m.len() as f64 / 1e6);
        println!(
            "live: {generations} generations of {popsize} on the simulated rig, --jobs 2, images at the default 10 fps"
        );
        println!("live: without --live: peak {plain_mb:.0} MB, {plain_s:.1} s");
        println!(
            "live: with --live:    peak {live_mb:.0} MB, {live_s:.1} s (live.rrd {file_mb:.0} MB)"
        );
        println!(
            "live: peak memory ratio {:.3} (goal <= 1.2), time ratio {:.3}",
            live_mb / plain_mb,
            live_s / plain_s
        );
        Ok(())
    })();
    let _ = Command::new("kill")
        .args(["-TERM", "--", &format!("-{}", server.id())])
        .status();
    let _ = server.wait();
    let _ = std::fs::remove_dir_all(&dir);
    result
}
