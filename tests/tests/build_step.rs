//! The bake as a build step (issue 17): `--if-changed`, `--depfile`, `--json`, and the recipes of
//! docs/BUILD.md run for real by GNU make, ninja and CMake (installed by `.ci/run`): the first
//! build bakes, a second does nothing, a changed frame re-bakes, a touched frame re-runs the rule
//! but leaves the package as it was, a changed option re-bakes, an added frame re-bakes, a
//! deleted frame re-bakes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, SystemTime};

use cloudloop_format::Package;
use cloudloop_tests::{bin, npy_f32, root, tempdir};

const SIDE: usize = 8;
const FRAMES: usize = 14;

/// Frame `t`: a soft blob orbiting the grid's centre with a period of 7 frames (so the sequence
/// loops); `gain` scales it (a different gain is a changed frame).
fn frame(t: usize, gain: f32) -> Vec<u8> {
    let a = std::f32::consts::TAU * t as f32 / 7.0;
    let c = [3.5 + 2.0 * a.cos(), 3.5 + 2.0 * a.sin(), 3.5];
    let mut v = Vec::with_capacity(SIDE.pow(3));
    for z in 0..SIDE {
        for y in 0..SIDE {
            for x in 0..SIDE {
                let d2 = [x, y, z]
                    .iter()
                    .zip(c)
                    .map(|(&p, c)| (p as f32 - c).powi(2))
                    .sum::<f32>();
                v.push(gain * (-d2 / 3.0).exp());
            }
        }
    }
    npy_f32([SIDE; 3], &v)
}

fn frame_path(frames: &Path, t: usize) -> PathBuf {
    frames.join(format!("frame_{t:04}.npy"))
}

fn write_frames(frames: &Path, n: usize) {
    std::fs::create_dir_all(frames).unwrap();
    for t in 0..n {
        std::fs::write(frame_path(frames, t), frame(t, 1.0)).unwrap();
    }
}

/// The fenced block after `<!-- tested: NAME -->` in docs/BUILD.md, with `cloudloop-bake`
/// replaced by the built binary.
fn recipe(name: &str) -> String {
    let doc = std::fs::read_to_string(root().join("docs/BUILD.md")).unwrap();
    let marker = format!("<!-- tested: {name} -->\n");
    let start = doc
        .find(&marker)
        .unwrap_or_else(|| panic!("no {marker:?} in BUILD.md"));
    let rest = &doc[start + marker.len()..];
    let body = &rest[rest.find('\n').unwrap() + 1..];
    let end = body.find("\n```").expect("closing fence");
    let bake = bin("cloudloop-bake");
    body[..=end]
        .replace("?= cloudloop-bake", &format!("?= {}", bake.display()))
        .replace(
            "bake = cloudloop-bake",
            &format!("bake = {}", bake.display()),
        )
        .replace(
            "CLOUDLOOP_BAKE cloudloop-bake",
            &format!("CLOUDLOOP_BAKE {}", bake.display()),
        )
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

/// Waits until a file written now gets a later modification time than `p` has, so that the next
/// change is newer than `p` whatever the file system's time granularity.
fn wait_past(p: &Path) {
    let probe = p.with_extension("probe");
    let before = mtime(p);
    for _ in 0..2000 {
        std::fs::write(&probe, b"").unwrap();
        if mtime(&probe) > before {
            std::fs::remove_file(&probe).unwrap();
            return;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    panic!("the clock does not advance past {}", p.display());
}

/// Sets `p`'s modification time to now without changing its bytes.
fn touch(p: &Path) {
    let f = std::fs::File::options().write(true).open(p).unwrap();
    f.set_modified(SystemTime::now()).unwrap();
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Expect {
    /// The build tool did not run the rule.
    Nothing,
    /// The rule ran and found the package up to date.
    UpToDate,
    /// The rule ran and baked.
    Baked,
}

/// A recipe under test: a folder with `frames/`, the build command, and how a run of the rule
/// shows in the tool's output.
struct Rig {
    dir: tempfile::TempDir,
    package: PathBuf,
    build: Box<dyn Fn(&Path) -> Command>,
    ran: &'static str,
    /// Whether an up-to-date run touches the package.
    touches: bool,
    /// Whether the tool forgets a dependency that left the depfile (CMake's Makefile generator
    /// keeps it: the rule then re-runs on every build, finding the package up to date).
    forgets_deleted: bool,
}

impl Rig {
    fn frames(&self) -> PathBuf {
        self.dir.path().join("frames")
    }

    fn step(&self, label: &str, expect: Expect) {
        let before = self
            .package
            .exists()
            .then(|| (std::fs::read(&self.package).unwrap(), mtime(&self.package)));
        let out = (self.build)(self.dir.path()).output().unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "{label}: build failed:\n{text}");
        let ran = text.contains(self.ran);
        let baked = text.lines().any(|l| l.starts_with("baked "));
        let up_to_date = text.contains(" is up to date (");
        let got = match (ran, baked, up_to_date) {
            (false, false, false) => Expect::Nothing,
            (true, false, true) => Expect::UpToDate,
            (true, true, false) => Expect::Baked,
            _ => panic!("{label}: unclear outcome:\n{text}"),
        };
        assert_eq!(got, expect, "{label}:\n{text}");
        let after = std::fs::read(&self.package).unwrap();
        match (expect, before) {
            (Expect::Baked, Some((bytes, _))) => {
                assert_ne!(after, bytes, "{label}: baked the same package")
            }
            (Expect::Baked, None) => {}
            (_, Some((bytes, time))) => {
                assert_eq!(after, bytes, "{label}: the package changed");
                let touched = mtime(&self.package) > time;
                assert_eq!(
                    touched,
                    expect == Expect::UpToDate && self.touches,
                    "{label}"
                );
            }
            (_, None) => panic!("{label}: no package"),
        }
    }

    fn frames_in_package(&self) -> u32 {
        Package::open(&self.package).unwrap().meta().frames
    }

    fn interval_in_package(&self) -> String {
        let p = Package::open(&self.package).unwrap();
        p.meta().bake_option("interval").unwrap().to_owned()
    }

    /// The scenario of the module docs; `change_option` switches `--interval 3` to 4.
    fn exercise(&self, change_option: &dyn Fn(&Path)) {
        write_frames(&self.frames(), FRAMES);
        self.step("first build", Expect::Baked);
        assert_eq!(self.frames_in_package(), FRAMES as u32);
        self.step("second build", Expect::Nothing);

        wait_past(&self.package);
        std::fs::write(frame_path(&self.frames(), 5), frame(5, 0.5)).unwrap();
        self.step("a frame's content changed", Expect::Baked);
        self.step("after the change", Expect::Nothing);

        wait_past(&self.package);
        touch(&frame_path(&self.frames(), 2));
        self.step("a frame touched", Expect::UpToDate);
        self.step("after the touch", Expect::Nothing);

        wait_past(&self.package);
        assert_eq!(self.interval_in_package(), "3");
        change_option(self.dir.path());
        self.step("an option changed", Expect::Baked);
        assert_eq!(self.interval_in_package(), "4");
        self.step("after the option change", Expect::Nothing);

        wait_past(&self.package);
        let added = frame_path(&self.frames(), FRAMES);
        std::fs::write(&added, frame(FRAMES, 1.0)).unwrap();
        self.step("a frame added", Expect::Baked);
        assert_eq!(self.frames_in_package(), FRAMES as u32 + 1);
        self.step("after the addition", Expect::Nothing);

        wait_past(&self.package);
        std::fs::remove_file(&added).unwrap();
        self.step("a frame deleted", Expect::Baked);
        assert_eq!(self.frames_in_package(), FRAMES as u32);
        if self.forgets_deleted {
            self.step("after the deletion", Expect::Nothing);
        } else {
            for _ in 0..2 {
                self.step("after the deletion", Expect::UpToDate);
            }
        }
    }
}

/// Rewrites `file` in `dir` with `--interval 3` replaced by `--interval 4`.
fn edit_interval(file: &'static str) -> impl Fn(&Path) {
    move |dir: &Path| {
        let p = dir.join(file);
        let s = std::fs::read_to_string(&p).unwrap();
        assert!(s.contains("--interval 3"), "{file}");
        std::fs::write(&p, s.replace("--interval 3", "--interval 4")).unwrap();
    }
}

fn make_rig(makefile: String, vars: std::rc::Rc<std::cell::RefCell<Vec<String>>>) -> Rig {
    let dir = tempdir();
    std::fs::write(dir.path().join("Makefile"), makefile).unwrap();
    Rig {
        package: dir.path().join("cloud.cloudloop"),
        dir,
        build: Box::new(move |d| {
            let mut c = Command::new("make");
            c.current_dir(d).args(vars.borrow().iter());
            c
        }),
        ran: " -o cloud.cloudloop ",
        touches: true,
        forgets_deleted: true,
    }
}

#[test]
fn make_recipe_rebakes_exactly_when_needed() {
    let rig = make_rig(recipe("make"), Default::default());
    rig.exercise(&edit_interval("Makefile"));
    let dep = std::fs::read_to_string(rig.dir.path().join("cloud.cloudloop.d")).unwrap();
    assert!(
        dep.starts_with("cloud.cloudloop: \\\n frames/frame_0000.npy \\\n"),
        "{dep}"
    );
    assert!(dep.contains(" frames\nframes/frame_0000.npy:\n") && dep.ends_with("\nframes:\n"));
}

#[test]
fn make_stamp_recipe_sees_options_given_on_the_command_line() {
    let vars = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
    let rig = make_rig(recipe("make-stamp"), vars.clone());
    rig.exercise(&|_| {
        *vars.borrow_mut() = vec!["BAKE_FLAGS=--interval 4 --extinction 1.5".into()];
    });
}

#[test]
fn ninja_recipe_rebakes_exactly_when_needed() {
    let dir = tempdir();
    // A step that depends on the package, to see restat = 1 spare it.
    let downstream =
        "\nrule copy\n  command = cp $in $out\nbuild copy.cloudloop: copy cloud.cloudloop\n";
    std::fs::write(dir.path().join("build.ninja"), recipe("ninja") + downstream).unwrap();
    let rig = Rig {
        package: dir.path().join("cloud.cloudloop"),
        dir,
        build: Box::new(|d| {
            let mut c = Command::new("ninja");
            c.current_dir(d).arg("-v");
            c
        }),
        ran: " -o cloud.cloudloop ",
        // --no-touch with restat = 1: ninja settles without the touch.
        touches: false,
        forgets_deleted: true,
    };
    rig.exercise(&edit_interval("build.ninja"));
    // A touched frame re-runs the bake, which finds the package up to date and leaves it alone,
    // and ninja skips the step downstream of it.
    wait_past(&rig.package);
    touch(&frame_path(&rig.frames(), 1));
    let out = (rig.build)(rig.dir.path()).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        text.contains(" is up to date (") && !text.contains("cp cloud.cloudloop"),
        "{text}"
    );
    assert_eq!(
        std::fs::read(rig.dir.path().join("copy.cloudloop")).unwrap(),
        std::fs::read(&rig.package).unwrap()
    );
}

fn cmake_rig(generator: &str) -> Rig {
    let dir = tempdir();
    std::fs::write(dir.path().join("CMakeLists.txt"), recipe("cmake")).unwrap();
    let build = dir.path().join("build");
    let out = Command::new("cmake")
        .current_dir(dir.path())
        .args(["-S", ".", "-B", "build", "-G", generator])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cmake configure failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Rig {
        package: build.join("cloud.cloudloop"),
        dir,
        build: Box::new(|d| {
            let mut c = Command::new("cmake");
            c.current_dir(d).args(["--build", "build"]);
            c
        }),
        ran: "Baking cloud.cloudloop",
        touches: true,
        forgets_deleted: generator == "Ninja",
    }
}

#[test]
fn cmake_recipe_rebakes_exactly_when_needed_with_make_and_ninja() {
    for generator in ["Unix Makefiles", "Ninja"] {
        let rig = cmake_rig(generator);
        rig.exercise(&edit_interval("CMakeLists.txt"));
    }
}

// ---- The command line itself. ----

fn bake_in(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(bin("cloudloop-bake"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

fn stdout_of(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "bake failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn json(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_str(&stdout_of(out)).unwrap()
}

#[test]
fn if_changed_reports_up_to_date_in_text_json_and_quietly() {
    let dir = tempdir();
    write_frames(&dir.path().join("frames"), FRAMES);
    let args = [
        "frames",
        "-o",
        "c.cloudloop",
        "--interval",
        "3",
        "--if-changed",
    ];
    let with = |extra: &[&str]| bake_in(dir.path(), &[&args[..], extra].concat());
    let first = json(&with(&["--json"]));
    assert_eq!(first["up_to_date"], false);
    assert_eq!(first["reason"], "it does not exist yet");
    assert_eq!(first["inputs"][3], "frames/frame_0003.npy");
    assert_eq!(first["frames"], FRAMES);
    let again = json(&with(&["--json"]));
    assert_eq!(again["up_to_date"], true, "{again}");
    assert_eq!(again["inputs"].as_array().unwrap().len(), FRAMES);
    assert_eq!(again["package_bytes"], first["package_bytes"]);
    assert_eq!(
        stdout_of(&with(&[])),
        format!("c.cloudloop is up to date ({FRAMES} frames)\n")
    );
    let quiet = with(&["--quiet"]);
    assert_eq!(stdout_of(&quiet), "");
    assert!(quiet.stderr.is_empty());
    // Without --if-changed the JSON says so too.
    let plain = json(&bake_in(dir.path(), &[&args[..5], &["--json"]].concat()));
    assert_eq!(
        (plain["up_to_date"].clone(), plain.get("reason")),
        (false.into(), None)
    );

    // A different option, a damaged package, a renamed frame: each bakes, saying why.
    let o = with(&["--sigma", "0.2"]);
    assert!(stdout_of(&o).starts_with("baked c.cloudloop"));
    let why = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(why.contains("option sigma was 0.1, is now 0.2"), "{why}");
    let pkg = dir.path().join("c.cloudloop");
    let bytes = std::fs::read(&pkg).unwrap();
    std::fs::write(&pkg, &bytes[..bytes.len() - 1]).unwrap();
    let o = with(&["--sigma", "0.2"]);
    let why = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(why.contains("the existing package does not open"), "{why}");
    assert_eq!(std::fs::read(&pkg).unwrap(), bytes);
    let frames = dir.path().join("frames");
    std::fs::rename(frame_path(&frames, 0), frames.join("frame_0000b.npy")).unwrap();
    let why = String::from_utf8_lossy(&with(&["--sigma", "0.2"]).stderr).into_owned();
    assert!(
        why.contains("frame 0 was frame_0000.npy, is now frames/frame_0000b.npy"),
        "{why}"
    );
    // --no-touch means nothing without --if-changed: a usage error.
    let o = bake_in(dir.path(), &["frames", "-o", "c.cloudloop", "--no-touch"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn depfile_spells_the_target_as_given_escapes_paths_and_lists_glob_folders() {
    let dir = tempdir();
    let frames = dir.path().join("my $frames #1");
    write_frames(&frames, FRAMES);
    std::fs::create_dir(dir.path().join("out")).unwrap();
    let o = bake_in(
        dir.path(),
        &[
            "my $frames #1/frame_*.npy",
            "-o",
            "./out/../out/c.cloudloop",
            "--depfile",
            "out/c.d",
            "--interval",
            "3",
            "--quiet",
        ],
    );
    stdout_of(&o);
    let dep = std::fs::read_to_string(dir.path().join("out/c.d")).unwrap();
    let esc = "my\\ $$frames\\ \\#1";
    assert!(
        dep.starts_with(&format!(
            "./out/../out/c.cloudloop: \\\n {esc}/frame_0000.npy \\\n"
        )),
        "{dep}"
    );
    assert!(
        dep.contains(&format!("{esc}/frame_0013.npy \\\n {esc}\n")),
        "{dep}"
    );
    assert!(
        dep.ends_with(&format!("\n{esc}/frame_0013.npy:\n{esc}:\n")),
        "{dep}"
    );
    assert_eq!(dep.lines().count(), 2 * (FRAMES + 1) + 1);
}

#[test]
fn depfile_problems_fail_before_any_work() {
    let dir = tempdir();
    let odd = dir.path().join("two\nlines");
    write_frames(&odd, FRAMES);
    let o = bake_in(
        dir.path(),
        &[
            "two\nlines",
            "-o",
            "c.cloudloop",
            "--depfile",
            "c.d",
            "--interval",
            "3",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("c.d: cannot list") && err.contains("line break"),
        "{err}"
    );
    assert!(!dir.path().join("c.cloudloop").exists() && !dir.path().join("c.d").exists());

    write_frames(&dir.path().join("frames"), FRAMES);
    let input = frame_path(&dir.path().join("frames"), 3);
    let before = std::fs::read(&input).unwrap();
    for (depfile, what) in [
        ("frames/frame_0003.npy", "the input"),
        ("./c.cloudloop", "the package"),
    ] {
        let o = bake_in(
            dir.path(),
            &[
                "frames",
                "-o",
                "c.cloudloop",
                "--depfile",
                depfile,
                "--interval",
                "3",
            ],
        );
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!("is the same file as {what}")),
            "{err}"
        );
    }
    assert_eq!(std::fs::read(&input).unwrap(), before);
    assert!(!dir.path().join("c.cloudloop").exists());
    let o = bake_in(
        dir.path(),
        &[
            "frames",
            "-o",
            "c.cloudloop",
            "--depfile",
            "no/such/c.d",
            "--interval",
            "3",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no/such/c.d"), "{err}");
    assert!(!dir.path().join("c.cloudloop").exists());

    // A package written into the input folder loops the build: the bake warns.
    let o = bake_in(
        dir.path(),
        &[
            "frames",
            "-o",
            "frames/c.cloudloop",
            "--depfile",
            "c.d",
            "--interval",
            "3",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    assert!(err.contains("is written into the input folder"), "{err}");
}

/// The `build.rs` of docs/BUILD.md in a crate of its own, built by the cargo that built this
/// test (offline: the crate has no dependencies).
#[test]
fn cargo_build_script_recipe_reruns_exactly_when_needed() {
    let dir = tempdir();
    let d = dir.path();
    std::fs::write(
        d.join("Cargo.toml"),
        "[package]\nname = \"clouds\"\nversion = \"0.1.0\"\nedition = \"2021\"\n\n[workspace]\n",
    )
    .unwrap();
    std::fs::create_dir(d.join("src")).unwrap();
    std::fs::write(
        d.join("src/lib.rs"),
        "pub const PACKAGE: &str = env!(\"CLOUD_PACKAGE\");\n",
    )
    .unwrap();
    std::fs::write(d.join("build.rs"), recipe("cargo")).unwrap();
    let frames = d.join("assets/frames");
    write_frames(&frames, FRAMES);
    let cargo = option_env!("CARGO").unwrap_or("cargo");
    // Whether cargo ran the build script, and the package it left in OUT_DIR.
    let build = |label: &str| -> (bool, PathBuf) {
        let out = Command::new(cargo)
            .current_dir(d)
            .args(["build", "--offline", "-v"])
            .env("CARGO_TARGET_DIR", d.join("target"))
            .env("CLOUDLOOP_BAKE", bin("cloudloop-bake"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{label}: cargo build failed:\n{err}");
        let ran = err.contains("build-script-build`");
        let build_dir = d.join("target/debug/build");
        let package = std::fs::read_dir(&build_dir)
            .unwrap()
            .map(|e| e.unwrap().path().join("out/cloud.cloudloop"))
            .find(|p| p.exists())
            .unwrap_or_else(|| panic!("{label}: no package in {}", build_dir.display()));
        (ran, package)
    };
    let (ran, package) = build("first build");
    assert!(ran);
    let frames_of = |p: &Path| Package::open(p).unwrap().meta().frames;
    assert_eq!(frames_of(&package), FRAMES as u32);
    let bytes = std::fs::read(&package).unwrap();
    assert!(!build("second build").0);

    wait_past(&package);
    touch(&frame_path(&frames, 2));
    assert!(build("a frame touched").0);
    assert_eq!(
        std::fs::read(&package).unwrap(),
        bytes,
        "touched: not re-baked"
    );
    assert!(!build("after the touch").0);

    wait_past(&package);
    std::fs::write(frame_path(&frames, 5), frame(5, 0.5)).unwrap();
    assert!(build("a frame's content changed").0);
    assert_ne!(std::fs::read(&package).unwrap(), bytes);

    wait_past(&package);
    std::fs::write(frame_path(&frames, FRAMES), frame(FRAMES, 1.0)).unwrap();
    assert!(build("a frame added").0);
    assert_eq!(frames_of(&package), FRAMES as u32 + 1);
    assert!(!build("after the addition").0);
}
