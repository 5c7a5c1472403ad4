//! Running the release binaries (`cloudloop-bake`, `cloudloop-play`) as child processes, with
//! their wall time and peak resident memory (`VmHWM`, polled).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

/// The release binary `name` next to this bench binary (target/release/), or a clear error.
pub fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("locating the bench binary")?;
    let dir = me
        .parent()
        .context("the bench binary has no parent folder")?;
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !path.is_file() {
        bail!(
            "{} not found next to the bench binary (in {}): build the binaries first with \
             `cargo build --release --workspace --bins` (`make bench` does this)",
            name,
            dir.display()
        );
    }
    Ok(path)
}

/// What a finished child left behind.
#[derive(Debug)]
pub struct ChildRun {
    pub stdout: String,
    pub stderr: String,
    pub success: bool,
    pub exit: String,
    /// Peak resident set of the child, bytes (ru_maxrss), if known.
    pub max_rss: Option<u64>,
    pub wall: f64,
}

/// Run `cmd` to completion, capturing stdout/stderr, and track its peak RSS.
///
/// Peak memory is the child's `VmHWM` from `/proc/<pid>/status`, polled every 2 ms while it
/// runs (a high-water mark, so a poll that comes late still sees an earlier peak; only growth in
/// the last poll interval before exit can be missed). `getrusage(RUSAGE_CHILDREN)` / `wait4`
/// cannot be used here: Linux carries the spawning process's own high-water mark through
/// `exec` into the child's `ru_maxrss`, so every child would report at least the bench's size.
pub fn run_measured(cmd: &mut Command) -> anyhow::Result<ChildRun> {
    let shown = format!("{cmd:?}");
    let t = Instant::now();
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {shown}"))?;
    let pid = child.id();
    let stop = Arc::new(AtomicBool::new(false));
    let poller = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let path = format!("/proc/{pid}/status");
            let mut peak: Option<u64> = None;
            while !stop.load(Ordering::Relaxed) {
                match std::fs::read_to_string(&path)
                    .ok()
                    .as_deref()
                    .and_then(vm_hwm)
                {
                    Some(v) => peak = Some(peak.map_or(v, |p| p.max(v))),
                    None => break, // exited (a zombie has no VmHWM) or no /proc
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            peak
        })
    };
    let mut err_pipe = child.stderr.take().context("stderr pipe")?;
    let err_thread = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err_pipe.read_to_string(&mut s);
        s
    });
    let mut stdout = String::new();
    let read = child
        .stdout
        .take()
        .context("stdout pipe")?
        .read_to_string(&mut stdout);
    // Stop polling before the child is reaped (its pid could be reused afterwards).
    stop.store(true, Ordering::Relaxed);
    let max_rss = poller.join().unwrap_or(None);
    let status = child
        .wait()
        .with_context(|| format!("waiting for {shown}"))?;
    read.with_context(|| format!("reading the output of {shown}"))?;
    let wall = t.elapsed().as_secs_f64();
    let stderr = err_thread.join().unwrap_or_default();
    Ok(ChildRun {
        stdout,
        stderr,
        success: status.success(),
        exit: status.to_string(),
        max_rss,
        wall,
    })
}

/// `VmHWM` of a `/proc/<pid>/status` text, bytes.
fn vm_hwm(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// One bake's summary (`cloudloop-bake --json`) plus the child's measurements.
#[derive(Debug, Clone)]
pub struct BakeRun {
    pub frames: usize,
    pub dims: [usize; 3],
    /// (stage name, seconds), in pipeline order.
    pub stages: Vec<(String, f64)>,
    pub total_seconds: f64,
    pub package_bytes: u64,
    pub f32_input_bytes: u64,
    pub transitions_kept: u64,
    pub reachable_frames: u64,
    pub max_rss: Option<u64>,
    pub wall: f64,
    /// The bounded bake's `memory` report, if any.
    pub memory: Option<serde_json::Value>,
}

impl BakeRun {
    /// A number of the `memory` report (0 when absent).
    pub fn memory_u64(&self, key: &str) -> u64 {
        self.memory
            .as_ref()
            .and_then(|m| m.get(key))
            .and_then(|v| v.as_u64())
            .unwrap_or(0)
    }

    pub fn stage(&self, name: &str) -> f64 {
        self.stages
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0.0, |s| s.1)
    }
}

/// Bake `inputs` into `out` with `extra` arguments, via the release binary.
pub fn bake(
    bake_bin: &Path,
    inputs: &[PathBuf],
    out: &Path,
    extra: &[String],
) -> anyhow::Result<BakeRun> {
    let mut cmd = Command::new(bake_bin);
    cmd.args(inputs)
        .arg("-o")
        .arg(out)
        .arg("--json")
        .args(extra);
    let run = run_measured(&mut cmd)?;
    if !run.success {
        bail!(
            "cloudloop-bake failed ({}) baking {} inputs into {}: {}",
            run.exit,
            inputs.len(),
            out.display(),
            run.stderr.trim()
        );
    }
    let v: serde_json::Value = serde_json::from_str(&run.stdout).with_context(|| {
        format!(
            "parsing the --json summary of the bake of {}",
            out.display()
        )
    })?;
    let num = |k: &str| v.get(k).and_then(|x| x.as_f64());
    let need = |k: &str| num(k).with_context(|| format!("bake summary lacks {k:?}"));
    let stages = v
        .get("stages")
        .and_then(|s| s.as_array())
        .context("bake summary lacks stages[]")?
        .iter()
        .map(|s| {
            Ok((
                s.get("stage")
                    .and_then(|x| x.as_str())
                    .context("stage name")?
                    .to_string(),
                s.get("seconds")
                    .and_then(|x| x.as_f64())
                    .context("stage seconds")?,
            ))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let dims_v = v
        .get("dims")
        .and_then(|d| d.as_array())
        .context("bake summary lacks dims")?;
    let mut dims = [0usize; 3];
    for (d, x) in dims.iter_mut().zip(dims_v) {
        *d = x.as_u64().context("dims entry")? as usize;
    }
    Ok(BakeRun {
        frames: need("frames")? as usize,
        dims,
        stages,
        total_seconds: need("total_seconds")?,
        package_bytes: need("package_bytes")? as u64,
        f32_input_bytes: need("f32_input_bytes")? as u64,
        transitions_kept: num("transitions_kept").unwrap_or(0.0) as u64,
        reachable_frames: num("reachable_frames").unwrap_or(0.0) as u64,
        max_rss: run.max_rss,
        wall: run.wall,
        memory: v.get("memory").cloned(),
    })
}

/// Arguments for baking `.raw` f32 frames of `dims`.
pub fn raw_args(dims: [usize; 3]) -> Vec<String> {
    vec![
        "--raw-dims".into(),
        format!("{},{},{}", dims[0], dims[1], dims[2]),
        "--raw-type".into(),
        "f32".into(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vm_hwm_reads_kib_as_bytes() {
        let status = "Name:\tcat\nVmPeak:\t  9000 kB\nVmHWM:\t    1234 kB\nVmRSS:\t 1000 kB\n";
        assert_eq!(vm_hwm(status), Some(1234 * 1024));
        assert_eq!(vm_hwm("Name:\tzombie\nState:\tZ\n"), None);
    }

    #[test]
    fn a_child_that_touches_memory_reports_at_least_that_much() {
        // `sh` itself is small; this only checks the plumbing: status, output and a peak.
        let run =
            run_measured(Command::new("sh").args(["-c", "echo out; echo err >&2; sleep 0.05"]))
                .expect("sh runs");
        assert!(run.success, "{}", run.exit);
        assert_eq!(run.stdout.trim(), "out");
        assert_eq!(run.stderr.trim(), "err");
        let rss = run.max_rss.expect("polled at least once during 50 ms");
        assert!(rss > 100 * 1024 && rss < 1 << 30, "{rss}");
        let fail = run_measured(Command::new("sh").args(["-c", "exit 3"])).expect("sh runs");
        assert!(!fail.success);
    }
}
