//! The farm bake (issue 15, part 3): `cloudloop-farm plan`, the tasks of every stage in any
//! order, `link`: the package is byte-identical to a one-shot `cloudloop-bake`; a task reruns
//! safely; `link` names a missing or stale output; a changed input is refused. And the same on
//! a real single-node Slurm (slurm-wlm + munge, started here in a temp dir and stopped by a
//! Drop guard) through `scripts/slurm-bake.sh`; skipped, saying why, only where Slurm cannot
//! start.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cloudloop_tests::{bin, root, run_err, run_ok, tempdir};

const DIMS: [usize; 3] = [12, 10, 8];
const FRAMES: usize = 20;

/// `FRAMES` raw f32 frames, `f_000.raw`, ..., in `dir`.
fn write_frames(dir: &Path) -> Vec<String> {
    std::fs::create_dir_all(dir).unwrap();
    let [nx, ny, nz] = DIMS;
    (0..FRAMES)
        .map(|t| {
            let mut bytes = Vec::with_capacity(nx * ny * nz * 4);
            let phase = t as f32 * std::f32::consts::TAU / 7.0;
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        let v = 0.5 + 0.5 * (0.37 * x as f32 + 0.21 * y as f32 + phase).sin()
                            - 0.03 * z as f32;
                        bytes.extend(v.max(0.0).to_le_bytes());
                    }
                }
            }
            let p = dir.join(format!("f_{t:03}.raw"));
            std::fs::write(&p, &bytes).unwrap();
            p.display().to_string()
        })
        .collect()
}

const BAKE: [&str; 6] = [
    "--raw-dims",
    "12,10,8",
    "--interval",
    "3",
    "--sun",
    "0.2,0.3,0.9",
];

fn one_shot(frames: &[String], out: &Path) -> Vec<u8> {
    let mut a: Vec<&str> = frames.iter().map(|s| s.as_str()).collect();
    let o = out.display().to_string();
    a.extend(BAKE);
    a.extend(["-o", &o, "-q"]);
    run_ok("cloudloop-bake", &a);
    std::fs::read(out).unwrap()
}

fn plan(frames: &[String], out: &Path, work: &Path, tasks: usize, extra: &[&str]) -> String {
    let mut a: Vec<&str> = vec!["plan"];
    a.extend(frames.iter().map(|s| s.as_str()));
    let (o, w, t) = (
        out.display().to_string(),
        work.display().to_string(),
        tasks.to_string(),
    );
    a.extend(BAKE);
    a.extend(extra);
    a.extend(["-o", &o, "--tasks", &t, "--work", &w]);
    run_ok("cloudloop-farm", &a)
}

fn task(work: &Path, stage: u32, index: usize) {
    let w = work.display().to_string();
    let (s, i) = (stage.to_string(), index.to_string());
    run_ok(
        "cloudloop-farm",
        &["task", &w, "--stage", &s, "--index", &i],
    );
}

fn plan_json(work: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(work.join("plan.json")).unwrap()).unwrap()
}

/// The stages as plan.json lists them: (stage, tasks).
fn stages(work: &Path) -> Vec<(u32, usize)> {
    plan_json(work)["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["stage"].as_u64().unwrap() as u32,
                s["tasks"].as_u64().unwrap() as usize,
            )
        })
        .collect()
}

#[test]
fn tasks_in_any_order_link_to_the_one_shot_bytes() {
    let dir = tempdir();
    let frames = write_frames(&dir.path().join("frames"));
    let want = one_shot(&frames, &dir.path().join("a.cloudloop"));
    for tasks in [1, 3, 6, FRAMES, 50] {
        let work = dir.path().join(format!("w{tasks}"));
        let out = dir.path().join(format!("b{tasks}.cloudloop"));
        let text = plan(&frames, &out, &work, tasks, &[]);
        let st = stages(&work);
        let k = tasks.min(FRAMES);
        assert_eq!(st, [(1, k), (2, k)], "{text}");
        assert!(text.contains(&format!("stage 1: {k} tasks")), "{text}");
        assert!(text.contains(&format!("stage 2: {k} tasks")), "{text}");
        for &(s, k) in &st {
            // Backwards, so no task runs in index order.
            for i in (0..k).rev() {
                task(&work, s, i);
            }
        }
        run_ok("cloudloop-farm", &["link", &work.display().to_string()]);
        assert!(
            std::fs::read(&out).unwrap() == want,
            "--tasks {tasks}: the linked package differs from the one-shot bake"
        );
    }
}

#[test]
fn every_bake_option_reaches_the_tasks() {
    let dir = tempdir();
    let frames = write_frames(&dir.path().join("frames"));
    for extra in [
        &[
            "--extinction",
            "0.8",
            "--sigma",
            "0.2",
            "--prune",
            "0.02",
            "--alpha",
            "0.9",
            "--codec",
            "raw",
            "--bits",
            "16",
            "--chunk-slices",
            "3",
            "--clamp",
        ][..],
        &["--level", "-3", "--grid", "other", "--raw-type", "f32"][..],
        // --extinction auto (the default) from every task's column depths, the skylight
        // channel and 16-bit attenuation.
        &["--skylight", "4", "--attenuation-bits", "16"][..],
    ] {
        let a = dir.path().join("a.cloudloop");
        let mut args: Vec<&str> = frames.iter().map(|s| s.as_str()).collect();
        let o = a.display().to_string();
        args.extend(BAKE);
        args.extend(extra);
        args.extend(["-o", &o, "-q"]);
        run_ok("cloudloop-bake", &args);
        let work = dir.path().join("w");
        let out = dir.path().join("b.cloudloop");
        plan(&frames, &out, &work, 3, extra);
        for (s, k) in stages(&work) {
            for i in 0..k {
                task(&work, s, i);
            }
        }
        run_ok("cloudloop-farm", &["link", &work.display().to_string()]);
        assert!(
            std::fs::read(&out).unwrap() == std::fs::read(&a).unwrap(),
            "{extra:?}: the linked package differs from the one-shot bake"
        );
    }
    // The command-line checks of cloudloop-bake, before any work.
    let work = dir.path().join("w2");
    let out = dir.path().join("c.cloudloop");
    for (bad, msg) in [
        (&["--level", "99"][..], "--level 99: zstd levels are"),
        (
            &["--interval", "2000000"][..],
            "--interval 2000000: must be between 1 and",
        ),
    ] {
        let mut a: Vec<String> = vec!["plan".into()];
        a.extend(frames.iter().cloned());
        a.extend(["--raw-dims", "12,10,8"].map(String::from));
        a.extend(bad.iter().map(|s| s.to_string()));
        a.extend([
            "-o".into(),
            out.display().to_string(),
            "--tasks".into(),
            "2".into(),
        ]);
        a.extend(["--work".into(), work.display().to_string()]);
        let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        let err = run_usage(&a);
        assert!(err.contains(msg), "{err}");
        assert!(!work.join("plan.json").exists());
    }
}

/// Runs cloudloop-farm and requires a usage error: exit 2, a message, no panic.
fn run_usage(args: &[&str]) -> String {
    let out = cloudloop_tests::run("cloudloop-farm", args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains("error") && !err.contains("panicked"), "{err}");
    err
}

/// Every file under `dir` with its bytes, sorted by path.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v = Vec::new();
    for sub in ["s1", "s2"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let p = e.unwrap().path();
            let b = std::fs::read(&p).unwrap();
            v.push((p, b));
        }
    }
    v.sort();
    v
}

#[test]
fn reruns_are_safe_and_link_names_missing_stale_and_changed() {
    let dir = tempdir();
    let frames = write_frames(&dir.path().join("frames"));
    let want = one_shot(&frames, &dir.path().join("a.cloudloop"));
    let work = dir.path().join("w");
    let w = work.display().to_string();
    let out = dir.path().join("b.cloudloop");
    plan(&frames, &out, &work, 4, &[]);

    // Link before stage 2 names every missing output.
    for i in 0..4 {
        task(&work, 1, i);
    }
    let err = run_err("cloudloop-farm", &["link", &w]);
    assert!(
        err.contains("tile-0000-0003.f64: missing (stage 2 task 3"),
        "{err}"
    );
    assert!(
        err.contains("frames-0002.enc: missing (stage 2 task 2)"),
        "{err}"
    );
    assert!(!out.exists());

    for i in 0..4 {
        task(&work, 2, i);
    }
    let before = snapshot(&work);
    // Rerunning finished tasks rewrites the same bytes, and leaves no temporary file.
    task(&work, 1, 2);
    task(&work, 2, 1);
    assert!(snapshot(&work) == before, "a rerun changed a task output");
    run_ok("cloudloop-farm", &["link", &w]);
    assert!(std::fs::read(&out).unwrap() == want);

    // A missing output is named.
    let tile = work.join("s2/tile-0001-0002.f64");
    std::fs::remove_file(&tile).unwrap();
    let err = run_err("cloudloop-farm", &["link", &w]);
    assert!(
        err.contains(&format!("{}: missing (stage 2 task", tile.display())),
        "{err}"
    );
    task(&work, 2, 1); // tile 5 = (1, 2) belongs to task 5 % 4 = 1
    run_ok("cloudloop-farm", &["link", &w]);

    // A damaged output is named.
    let enc = work.join("s2/frames-0003.enc");
    let mut b = std::fs::read(&enc).unwrap();
    let last = b.len() - 1;
    b[last] ^= 1;
    std::fs::write(&enc, &b).unwrap();
    let err = run_err("cloudloop-farm", &["link", &w]);
    assert!(err.contains("frames-0003.enc: damaged"), "{err}");
    task(&work, 2, 3);

    // A new plan (other options) makes every earlier output stale.
    plan(&frames, &out, &work, 4, &["--extinction", "0.7"]);
    let err = run_err("cloudloop-farm", &["link", &w]);
    assert!(
        err.contains("task-0000.json: stale (stage 1 task 0)"),
        "{err}"
    );

    // An input changed since the plan is refused by the task that reads it, naming it.
    plan(&frames, &out, &work, 4, &[]);
    let mut f = std::fs::read(&frames[7]).unwrap();
    f[0] ^= 0x40;
    std::fs::write(&frames[7], &f).unwrap();
    let err = run_err(
        "cloudloop-farm",
        &["task", &w, "--stage", "1", "--index", "1"],
    );
    assert!(
        err.contains(&format!("{}: changed since the plan", frames[7])),
        "{err}"
    );
    // An out-of-range task: a clear error.
    let err = run_usage(&["task", &w, "--stage", "2", "--index", "4"]);
    assert!(err.contains("--index 4: stage 2 has tasks 0 to 3"), "{err}");

    // A VDB sequence is refused by plan, naming the file (not farmed yet).
    let vdb = dir.path().join("cloud_0001.vdb");
    std::fs::write(&vdb, b"not read").unwrap();
    let v = vdb.display().to_string();
    let o = out.display().to_string();
    let err = run_err(
        "cloudloop-farm",
        &["plan", &v, "-o", &o, "--tasks", "2", "--work", &w],
    );
    assert!(
        err.contains(&format!("{v}: the farm bake takes .raw and .npy frames")),
        "{err}"
    );
}

/// A free TCP port on localhost.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The daemons of the test cluster: killed and reaped on drop, on success or failure.
struct Cluster {
    conf: PathBuf,
    user: String,
    children: Vec<Child>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Jobs still queued or running (a failed assertion) go first, so that no job step
        // outlives the daemons; this controller is the test's own.
        if self.children.len() == 3 {
            let _ = self
                .cmd("scancel")
                .args(["--quiet", "--user", &self.user])
                .status();
        }
        for c in self.children.iter_mut().rev() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Cluster {
    fn cmd(&self, prog: &str) -> Command {
        let mut c = Command::new(prog);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn spawn(&mut self, c: &mut Command, log: &Path) -> Result<(), String> {
        let f = std::fs::File::create(log).map_err(|e| e.to_string())?;
        let child = c
            .stdout(f.try_clone().map_err(|e| e.to_string())?)
            .stderr(f)
            .stdin(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start {c:?}: {e}"))?;
        self.children.push(child);
        Ok(())
    }

    /// munged, slurmctld and slurmd for localhost under `dir`; `Err` says why not.
    fn start(dir: &Path) -> Result<Cluster, String> {
        for prog in ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo"] {
            let found = ["/usr/sbin", "/usr/bin", "/sbin", "/bin"]
                .iter()
                .any(|d| Path::new(d).join(prog).exists());
            if !found {
                return Err(format!(
                    "{prog} is not installed (apt-get install slurm-wlm munge)"
                ));
            }
        }
        for sub in ["state", "spool"] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
        }
        let key = dir.join("munge.key");
        let st = Command::new("dd")
            .args(["if=/dev/urandom", "bs=1024", "count=1", "status=none"])
            .arg(format!("of={}", key.display()))
            .status()
            .map_err(|e| format!("dd: {e}"))?;
        assert!(st.success(), "dd of the munge key failed");
        std::fs::set_permissions(&key, std::os::unix::fs::PermissionsExt::from_mode(0o400))
            .unwrap();
        let sock = dir.join("munge.sock");
        let user = String::from_utf8(Command::new("id").arg("-un").output().unwrap().stdout)
            .unwrap()
            .trim()
            .to_string();
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let d = dir.display();
        let conf = dir.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=cloudloop-test\nSlurmctldHost=localhost\nSlurmUser={user}\n\
                 SlurmdUser={user}\nSlurmctldPort={}\nSlurmdPort={}\nAuthType=auth/munge\n\
                 CredType=cred/munge\nAuthInfo=socket={}\nStateSaveLocation={d}/state\n\
                 SlurmdSpoolDir={d}/spool\nSlurmctldPidFile={d}/slurmctld.pid\n\
                 SlurmdPidFile={d}/slurmd.pid\nSlurmctldLogFile={d}/slurmctld.log\n\
                 SlurmdLogFile={d}/slurmd.log\nProctrackType=proctrack/linuxproc\n\
                 TaskPlugin=task/none\nSelectType=select/cons_tres\n\
                 SelectTypeParameters=CR_Core\nJobAcctGatherType=jobacct_gather/none\n\
                 AccountingStorageType=accounting_storage/none\nMpiDefault=none\n\
                 ReturnToService=2\nSchedulerParameters=sched_min_interval=100000\n\
                 NodeName=localhost CPUs={cpus} RealMemory=512 State=UNKNOWN\n\
                 PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP\n",
                free_port(),
                free_port(),
                sock.display()
            ),
        )
        .unwrap();
        let mut c = Cluster {
            conf,
            user,
            children: Vec::new(),
        };
        c.spawn(
            Command::new("munged")
                .arg("-F")
                .arg(format!("--key-file={}", key.display()))
                .arg(format!("--socket={}", sock.display()))
                .arg(format!("--pid-file={d}/munged.pid"))
                .arg(format!("--log-file={d}/munged.log"))
                .arg(format!("--seed-file={d}/munged.seed")),
            &dir.join("munged.out"),
        )?;
        let t = Instant::now();
        while !sock.exists() {
            if t.elapsed() > Duration::from_secs(10) {
                return Err(format!(
                    "munged did not start: {}",
                    tail(&dir.join("munged.out"))
                ));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let mut ctld = c.cmd("slurmctld");
        ctld.args(["-D", "-i"]);
        c.spawn(&mut ctld, &dir.join("slurmctld.out"))?;
        let mut slurmd = c.cmd("slurmd");
        slurmd.arg("-D");
        c.spawn(&mut slurmd, &dir.join("slurmd.out"))?;
        let t = Instant::now();
        loop {
            let out = c.cmd("sinfo").args(["-h", "-o", "%T"]).output();
            if let Ok(o) = out {
                if String::from_utf8_lossy(&o.stdout).trim() == "idle" {
                    return Ok(c);
                }
            }
            if t.elapsed() > Duration::from_secs(30) {
                return Err(format!(
                    "the node did not come up idle in 30 s: {} {}",
                    tail(&dir.join("slurmctld.log")),
                    tail(&dir.join("slurmd.log"))
                ));
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

fn tail(p: &Path) -> String {
    let s = std::fs::read_to_string(p).unwrap_or_default();
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(5)..].join("\n")
}

#[test]
fn slurm_job_arrays_link_to_the_one_shot_bytes() {
    let dir = tempdir();
    let frames = write_frames(&dir.path().join("frames"));
    let want = one_shot(&frames, &dir.path().join("a.cloudloop"));
    let cluster = match Cluster::start(&dir.path().join("slurm")) {
        Ok(c) => c,
        Err(why) => {
            println!("skipped: Slurm cannot start here: {why}");
            return;
        }
    };
    let work = dir.path().join("w");
    let out = dir.path().join("b.cloudloop");
    plan(&frames, &out, &work, 3, &[]);
    let jobs = submit(&cluster, &work);
    wait_for(&cluster, &jobs);
    let logs = std::fs::read_dir(work.join("logs"))
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            format!("{}:\n{}", p.display(), std::fs::read_to_string(&p).unwrap())
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(out.exists(), "no package after the jobs ran; logs:\n{logs}");
    assert!(
        std::fs::read(&out).unwrap() == want,
        "the Slurm-linked package differs from the one-shot bake"
    );
    assert!(logs.contains("linked "), "{logs}");
    // One log per array element and the link job's.
    assert_eq!(
        std::fs::read_dir(work.join("logs")).unwrap().count(),
        7,
        "{logs}"
    );

    // A failing task (an input changed after the plan) cancels the later stages and the link
    // instead of leaving them pending forever (--kill-on-invalid-dep=yes).
    let work = dir.path().join("w2");
    let out = dir.path().join("c.cloudloop");
    plan(&frames, &out, &work, 3, &[]);
    let mut f = std::fs::read(&frames[0]).unwrap();
    f[0] ^= 0x40;
    std::fs::write(&frames[0], &f).unwrap();
    let jobs = submit(&cluster, &work);
    wait_for(&cluster, &jobs);
    assert!(!out.exists(), "linked despite a failed task");
    let log0 = std::fs::read_to_string(work.join("logs/stage-1-0.log")).unwrap();
    assert!(log0.contains("changed since the plan"), "{log0}");
    assert!(
        !work.join("logs/link.log").exists(),
        "the link job ran after a failed stage"
    );
    drop(cluster);
}

/// Runs scripts/slurm-bake.sh on `work`; returns every job id it reported.
fn submit(cluster: &Cluster, work: &Path) -> Vec<String> {
    let o = cluster
        .cmd("bash")
        .arg(root().join("scripts/slurm-bake.sh"))
        .arg(work)
        .env("CLOUDLOOP_FARM", bin("cloudloop-farm"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "slurm-bake.sh failed: {err}");
    let jobs: Vec<String> = err
        .lines()
        .filter_map(|l| {
            l.split("job array ")
                .nth(1)
                .or(l.split("link: job ").nth(1))
        })
        .map(|s| s.split_whitespace().next().unwrap().to_string())
        .collect();
    assert_eq!(jobs.len(), 3, "{err}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        stdout.trim(),
        jobs[2],
        "the script prints the link job's id"
    );
    jobs
}

/// Waits (at most 120 s) until `squeue` lists none of `jobs`.
fn wait_for(cluster: &Cluster, jobs: &[String]) {
    let t = Instant::now();
    loop {
        let q = cluster
            .cmd("squeue")
            .args(["-h", "-j", &jobs.join(",")])
            .output()
            .unwrap();
        if q.status.success() && q.stdout.is_empty() {
            return;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "jobs still queued after 120 s: {}",
            String::from_utf8_lossy(&q.stdout)
        );
        std::thread::sleep(Duration::from_millis(300));
    }
}
