//! tidy: keeps the invariants of ARCHITECTURE.md true as the tree changes.
//!
//! * `format` depends on no thread pool and no CLI crate; the `player` library with
//!   `default-features = false` depends on no CLI, image or bake crate; the GPU renderer
//!   library `gpu` on no window system, CLI, image or bake crate (resolved graphs, from
//!   `cargo tree`).
//! * The `unsafe` sites of non-test code (workspace members and [`OUTSIDE_WORKSPACE`]) are
//!   exactly those of [`UNSAFE_ALLOWLIST`].
//! * Every subcommand of every workspace binary (from its `--help`) appears in README.md.
//! * Every workspace member except [`README_EXEMPT`] has a README.md.
//! * No non-test source file has more than [`MAX_LINES`] lines before its `#[cfg(test)]`.
//!
//! The tables below are the policy; the functions after them only check. Each checker is also
//! run on planted bad cases (module `checkers`), so a rule that stops working fails here too.
//!
//! Needs the built binaries (`cargo build --workspace --bins`, as `make test` does) for the
//! subcommand rule, and `cargo` (the one running the tests, `$CARGO`) for the others.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use cloudloop_tests::{bin, root};

// ---------------------------------------------------------------------------------------------
// Policy tables. Later issues extend them; each entry says why.
// ---------------------------------------------------------------------------------------------

/// Which features a dependency rule resolves the package with.
#[derive(Debug, Clone, Copy)]
enum Features {
    /// `--all-features`: no feature may bring the crate in.
    All,
    /// `--no-default-features`: what an engine embedding the library gets.
    NoDefault,
}

/// Crates that must not appear in a package's resolved graph of normal dependencies.
#[derive(Debug)]
struct DepRule {
    package: &'static str,
    features: Features,
    forbidden: &'static [&'static str],
    why: &'static str,
}

const DEPENDENCY_RULES: &[DepRule] = &[
    DepRule {
        package: "cloudloop-format",
        features: Features::All,
        forbidden: &["rayon", "clap"],
        why: "format has no thread pool and no CLI: parallelism is the caller's business",
    },
    DepRule {
        package: "cloudloop-player",
        features: Features::NoDefault,
        forbidden: &[
            "clap",
            "png",
            "gif",
            "image",
            "vdb-rs",
            "cloudloop-bake",
            "cloudloop-preview",
            "cloudloop-synth",
            "cloudloop-cli",
        ],
        why: "the lean player an engine links has no CLI, image or bake crate",
    },
    DepRule {
        package: "cloudloop-ffi",
        features: Features::All,
        forbidden: &[
            "clap",
            "png",
            "gif",
            "vdb-rs",
            "cloudloop-bake",
            "cloudloop-preview",
            "cloudloop-synth",
            "cloudloop-cli",
        ],
        why: "libcloudloop, linked into engines, is the lean player and nothing else",
    },
    DepRule {
        package: "cloudloop-preview",
        features: Features::NoDefault,
        forbidden: &[
            "clap",
            "cloudloop-cli",
            "cloudloop-bake",
            "cloudloop-player",
        ],
        why: "the preview renderer library (and so the GPU renderer built on it) has no command \
              line: its view flags are behind the `cli` feature",
    },
    DepRule {
        package: "cloudloop-gpu",
        features: Features::All,
        forbidden: &[
            "winit",
            "clap",
            "anyhow",
            "png",
            "gif",
            "cloudloop-cli",
            "cloudloop-bake",
            "cloudloop-synth",
            "cloudloop-vdbout",
            "vdb-rs",
        ],
        why: "the GPU renderer library is what a second front end (a web page, an engine \
              plug-in) builds on: no window system, no command line, no image files, never the \
              bake",
    },
    DepRule {
        package: "cloudloop-view",
        features: Features::All,
        forbidden: &[
            "cloudloop-bake",
            "cloudloop-synth",
            "cloudloop-vdbout",
            "vdb-rs",
        ],
        why: "the GPU viewer is runtime: it plays packages through the player library, never \
              bakes them",
    },
    DepRule {
        package: "cloudloop-farm",
        features: Features::All,
        forbidden: &["cloudloop-player", "cloudloop-preview", "cloudloop-synth"],
        why: "the farm moves the bake library's stages between processes: no player, renderer \
              or simulator (png/gif come with cloudloop-cli's image helpers)",
    },
];

/// Every file of non-test code that contains `unsafe`: (path from the repository root, number
/// of `unsafe` tokens, why). Anything else with `unsafe` fails, and so does a count that changed.
const UNSAFE_ALLOWLIST: &[(&str, usize, &str)] = &[
    (
        "format/src/reader/mmap.rs",
        1,
        "the memory map of a package file (`map_file`, memmap2::Mmap::map)",
    ),
    (
        "isa/src/lib.rs",
        3,
        "the run-time vector unit (`run_on`): calling the `#[target_feature]` AVX2 and AVX-512 \
         instantiations of a kernel, each after `Isa::is_available` detected the features; \
         every numeric kernel of bake and player dispatches through it, so they stay \
         `forbid(unsafe_code)`; and `prefetch`, the SSE cache hint `_mm_prefetch` (baseline on \
         x86-64, never faults)",
    ),
    (
        "cli/src/sigbus.rs",
        3,
        "the SIGBUS handler of cloudloop-play and cloudloop-view (a package truncated while \
         mapped): async-signal-safe write(2) and _exit(2), and installing it with sigaction(2)",
    ),
    (
        "ffi/src/lib.rs",
        6,
        "the C ABI's pointer helpers: `deref`/`deref_mut` (NULL-checked raw pointer to \
         reference) and `c_path` (a NUL-terminated C string)",
    ),
    (
        "ffi/src/package.rs",
        18,
        "the C ABI: `unsafe extern \"C\"` cl_package_* entry points taking raw pointers, their \
         NULL-checked dereferences, the caller's buffer of cl_package_source_plane as a slice, \
         and Box::from_raw of a handle in cl_package_close",
    ),
    (
        "ffi/src/player.rs",
        27,
        "the C ABI: `unsafe extern \"C\"` cl_player_* entry points taking raw pointers, their \
         NULL-checked dereferences, the caller's float buffers of cl_player_next_f32 and \
         cl_player_channel_f32 as slices, the last frame's skylight plane (kept as a pointer \
         into the player's buffers until its next call) as a slice, and Box::from_raw of a \
         handle in cl_player_free",
    ),
    (
        "python/src/arrays.rs",
        1,
        "the read-only zero-copy numpy view of a plane (numpy's PyArray1::borrow_from_array), \
         its owner kept alive as the array's base",
    ),
];

/// Source folders outside the workspace whose code the `unsafe` and line rules also cover:
/// (folder, why it is outside). `fuzz/` is not among them: it is test code.
const OUTSIDE_WORKSPACE: &[(&str, &str)] = &[(
    "python/src",
    "the PyO3 crate, built by maturin (`pip install ./python`), not by cargo test",
)];

/// Workspace members that need no README: internal test and benchmark crates.
const README_EXEMPT: &[(&str, &str)] = &[
    (
        "cloudloop-tests",
        "end-to-end tests, documented in ARCHITECTURE.md",
    ),
    (
        "cloudloop-bench",
        "the benchmark, documented in BENCHMARKS.md",
    ),
];

/// Longest a non-test source file may be before its `#[cfg(test)]` (issue 10).
const MAX_LINES: usize = 600;

// ---------------------------------------------------------------------------------------------
// The rules on the real tree.
// ---------------------------------------------------------------------------------------------

#[test]
fn dependency_rules_hold_in_the_resolved_graphs() {
    let mut failures = Vec::new();
    for rule in DEPENDENCY_RULES {
        let tree = cargo_tree(rule.package, rule.features);
        assert_eq!(
            tree.split_whitespace().next(),
            Some(rule.package),
            "cargo tree printed no graph for {}:\n{tree}",
            rule.package
        );
        for hit in forbidden_in_tree(&tree, rule.forbidden) {
            failures.push(format!(
                "{} ({:?} features) depends on {hit}: {}",
                rule.package, rule.features, rule.why
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn unsafe_sites_are_exactly_the_allowlist() {
    let ws = Workspace::load();
    let mut found = BTreeMap::new();
    for file in ws.non_test_sources() {
        let code = code_only(&read(&ws.root.join(&file)));
        let n = count_unsafe(&strip_cfg_test_items(&code).code);
        if n > 0 {
            found.insert(file, n);
        }
    }
    let problems = unsafe_mismatches(&found, UNSAFE_ALLOWLIST);
    assert!(
        problems.is_empty(),
        "unsafe outside the allowlist of tests/tests/tidy.rs (extend it with a reason, or remove \
         the unsafe):\n{}",
        problems.join("\n")
    );
}

#[test]
fn every_subcommand_is_in_the_readme() {
    let ws = Workspace::load();
    let readme = read(&ws.root.join("README.md"));
    let mut missing = Vec::new();
    for name in &ws.binaries {
        let out = Command::new(bin(name))
            .arg("--help")
            .output()
            .unwrap_or_else(|e| panic!("cannot run {name} --help: {e}"));
        assert!(out.status.success(), "{name} --help failed: {out:?}");
        let help = String::from_utf8_lossy(&out.stdout);
        missing.extend(missing_in_readme(&readme, name, &subcommands(&help)));
    }
    assert!(
        missing.is_empty(),
        "README.md does not show these subcommands (as `<binary> <subcommand>`):\n{}",
        missing.join("\n")
    );
}

#[test]
fn every_library_crate_has_a_readme() {
    let ws = Workspace::load();
    let missing = missing_readmes(&ws.root, &ws.members, README_EXEMPT);
    assert!(
        missing.is_empty(),
        "workspace members without a README.md:\n{}",
        missing.join("\n")
    );
}

#[test]
fn no_source_file_is_over_the_line_limit_before_its_tests() {
    let ws = Workspace::load();
    let files = ws.non_test_sources();
    // The scan sees every crate root outside the test folders.
    for r in &ws.crate_roots {
        if !r.components().any(|c| c.as_os_str() == "tests") {
            assert!(files.contains(r), "{} not scanned", r.display());
        }
    }
    let mut long = Vec::new();
    for file in files {
        let n = lines_before_tests(&read(&ws.root.join(&file)));
        if n > MAX_LINES {
            long.push((n, file));
        }
    }
    long.sort_by(|a, b| b.cmp(a));
    let list: Vec<String> = long
        .iter()
        .map(|(n, f)| format!("{n:>6}  {}", f.display()))
        .collect();
    assert!(
        list.is_empty(),
        "source files over {MAX_LINES} lines before their #[cfg(test)] (split them along their \
         seams):\n{}",
        list.join("\n")
    );
}

// ---------------------------------------------------------------------------------------------
// The workspace, from `cargo metadata`.
// ---------------------------------------------------------------------------------------------

fn cargo() -> Command {
    // The cargo running the tests; else the one that built them.
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| env!("CARGO").into());
    let mut c = Command::new(cargo);
    c.current_dir(root());
    c
}

fn run_cargo(args: &[&str]) -> String {
    let out = cargo()
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run cargo {args:?}: {e}"));
    assert!(
        out.status.success(),
        "cargo {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("cargo prints UTF-8")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A workspace member: package name and folder (relative to the repository root).
#[derive(Debug, Clone)]
struct Member {
    name: String,
    dir: PathBuf,
}

#[derive(Debug)]
struct Workspace {
    root: PathBuf,
    members: Vec<Member>,
    /// Names of every `bin` target of the members.
    binaries: Vec<String>,
    /// Source files that are crate roots (lib, bin, test, bench, example targets), relative.
    crate_roots: BTreeSet<PathBuf>,
}

impl Workspace {
    fn load() -> Workspace {
        let json = run_cargo(&[
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ]);
        let meta: serde_json::Value = serde_json::from_str(&json).expect("cargo metadata JSON");
        let root = PathBuf::from(meta["workspace_root"].as_str().expect("workspace_root"));
        let ids: BTreeSet<&str> = meta["workspace_members"]
            .as_array()
            .expect("workspace_members")
            .iter()
            .filter_map(|v| v.as_str())
            .collect();
        let rel = |p: &str| {
            Path::new(p)
                .strip_prefix(&root)
                .unwrap_or(Path::new(p))
                .to_path_buf()
        };
        let mut ws = Workspace {
            root: root.clone(),
            members: Vec::new(),
            binaries: Vec::new(),
            crate_roots: BTreeSet::new(),
        };
        for pkg in meta["packages"].as_array().expect("packages") {
            if !ids.contains(pkg["id"].as_str().unwrap_or_default()) {
                continue;
            }
            let manifest = rel(pkg["manifest_path"].as_str().expect("manifest_path"));
            ws.members.push(Member {
                name: pkg["name"].as_str().expect("name").to_owned(),
                dir: manifest.parent().expect("manifest folder").to_path_buf(),
            });
            for t in pkg["targets"].as_array().expect("targets") {
                ws.crate_roots
                    .insert(rel(t["src_path"].as_str().expect("src_path")));
                let is_bin = t["kind"]
                    .as_array()
                    .is_some_and(|k| k.iter().any(|k| k == "bin"));
                if is_bin {
                    ws.binaries
                        .push(t["name"].as_str().expect("name").to_owned());
                }
            }
        }
        ws.binaries.sort();
        assert!(!ws.members.is_empty(), "no workspace members found");
        ws
    }

    /// Every `.rs` file of the members' folders that is not test code: not under a `tests`
    /// folder, not a `#[cfg(test)] mod x;` file (or a module inside one). `target` folders and
    /// hidden folders are skipped; `fuzz/` is outside the workspace.
    fn non_test_sources(&self) -> Vec<PathBuf> {
        let mut files = Vec::new();
        for m in &self.members {
            walk_rs(&self.root, &m.dir, &mut files);
        }
        for (dir, _why) in OUTSIDE_WORKSPACE {
            walk_rs(&self.root, Path::new(dir), &mut files);
        }
        files.retain(|f| !f.components().any(|c| c.as_os_str() == "tests"));
        files.sort();
        files.dedup();
        let test_files = test_module_files(&files, &self.crate_roots, |f| read(&self.root.join(f)));
        files.retain(|f| !test_files.contains(f));
        files
    }
}

/// Collects `.rs` files under `dir` (relative to `root`), skipping target and hidden folders.
fn walk_rs(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
    let entries =
        std::fs::read_dir(root.join(dir)).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    for entry in entries {
        let entry = entry.expect("folder entry");
        let name = entry.file_name().to_string_lossy().into_owned();
        let rel = dir.join(&name);
        let ty = entry.file_type().expect("file type");
        if ty.is_dir() {
            if !(name == "target" || name == "fuzz" || name.starts_with('.')) {
                walk_rs(root, &rel, out);
            }
        } else if name.ends_with(".rs") {
            out.push(rel);
        }
    }
}

/// `cargo tree` of one package's normal dependencies for the host target (the one built, so
/// `--offline` finds every crate), one crate a line.
fn cargo_tree(package: &str, features: Features) -> String {
    let flag = match features {
        Features::All => "--all-features",
        Features::NoDefault => "--no-default-features",
    };
    run_cargo(&[
        "tree",
        "--offline",
        "-p",
        package,
        flag,
        "-e",
        "normal",
        "--prefix",
        "none",
        "--format",
        "{p}",
    ])
}

// ---------------------------------------------------------------------------------------------
// Checkers: pure functions of text, tested on planted bad cases below.
// ---------------------------------------------------------------------------------------------

/// The forbidden crates that occur in `cargo tree --prefix none --format {p}` output (lines
/// `name vX.Y.Z [(path)] [(*)]`).
fn forbidden_in_tree(tree: &str, forbidden: &[&str]) -> Vec<String> {
    let present: BTreeSet<&str> = tree
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    forbidden
        .iter()
        .filter(|f| present.contains(**f))
        .map(|f| (*f).to_owned())
        .collect()
}

/// `src` with comments, string literals and char literals replaced by spaces (newlines kept,
/// so line numbers do not move). Handles nested block comments, raw strings (`r#"…"#`), byte
/// strings, escapes, and tells char literals from lifetimes.
fn code_only(src: &str) -> String {
    let c: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let blank = |out: &mut String, ch: char| out.push(if ch == '\n' { '\n' } else { ' ' });
    let ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    let mut i = 0;
    while i < c.len() {
        let ch = c[i];
        let next = c.get(i + 1).copied();
        if ch == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                blank(&mut out, c[i]);
                i += 1;
            }
        } else if ch == '/' && next == Some('*') {
            let mut depth = 0usize;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    blank(&mut out, c[i]);
                    i += 1;
                }
            }
        } else if ch == 'r'
            && (i == 0 || !ident(c[i - 1]) || (c[i - 1] == 'b' && (i < 2 || !ident(c[i - 2]))))
            && matches!(next, Some('"') | Some('#'))
        {
            // Maybe a raw string r"…", r#"…"#; r#ident is a raw identifier.
            let mut j = i + 1;
            while c.get(j) == Some(&'#') {
                j += 1;
            }
            if c.get(j) != Some(&'"') {
                out.push(ch);
                i += 1;
                continue;
            }
            let hashes = j - i - 1;
            out.push(ch);
            for _ in i + 1..=j {
                out.push(' ');
            }
            i = j + 1;
            while i < c.len() {
                if c[i] == '"' && (1..=hashes).all(|h| c.get(i + h) == Some(&'#')) {
                    for _ in 0..=hashes {
                        out.push(' ');
                    }
                    i += hashes + 1;
                    break;
                }
                blank(&mut out, c[i]);
                i += 1;
            }
        } else if ch == '"' {
            out.push(' ');
            i += 1;
            while i < c.len() {
                if c[i] == '\\' {
                    blank(&mut out, c[i]);
                    i += 1;
                    if i < c.len() {
                        blank(&mut out, c[i]);
                        i += 1;
                    }
                } else if c[i] == '"' {
                    out.push(' ');
                    i += 1;
                    break;
                } else {
                    blank(&mut out, c[i]);
                    i += 1;
                }
            }
        } else if ch == '\'' {
            // A char literal is '\…' (closing quote at least 3 further on: '\'', '\\', '\n',
            // '\u{…}') or 'x'; anything else ('a, 'static) is a lifetime.
            let close = if next == Some('\\') {
                (i + 3..c.len()).find(|&k| c[k] == '\'')
            } else if c.get(i + 2) == Some(&'\'') {
                Some(i + 2)
            } else {
                None
            };
            match close {
                Some(e) => {
                    for &k in &c[i..=e] {
                        blank(&mut out, k);
                    }
                    i = e + 1;
                }
                None => {
                    out.push(ch);
                    i += 1;
                }
            }
        } else {
            out.push(ch);
            i += 1;
        }
    }
    out
}

/// Code with its `#[cfg(test)]` items blanked, and the names of the `#[cfg(test)] mod x;`
/// declarations (modules in their own files).
#[derive(Debug, PartialEq)]
struct Stripped {
    code: String,
    test_file_mods: Vec<String>,
}

const CFG_TEST: &str = "#[cfg(test)]";

/// Blanks every `#[cfg(test)]` item of `code` (already [`code_only`]): the attribute, any
/// further attributes, and the item up to its `;` or its balanced `{…}` block. A file with an
/// inner `#![cfg(test)]` is blanked whole.
fn strip_cfg_test_items(code: &str) -> Stripped {
    let mut c: Vec<char> = code.chars().collect();
    let mut test_file_mods = Vec::new();
    let blank = |c: &mut Vec<char>, a: usize, b: usize| {
        let b = b.min(c.len());
        for ch in &mut c[a..b] {
            if *ch != '\n' {
                *ch = ' ';
            }
        }
    };
    let text: String = c.iter().filter(|ch| !ch.is_whitespace()).collect();
    if text.contains("#![cfg(test)]") {
        let n = c.len();
        blank(&mut c, 0, n);
        return Stripped {
            code: c.into_iter().collect(),
            test_file_mods,
        };
    }
    let pat: Vec<char> = CFG_TEST.chars().collect();
    let mut i = 0;
    while i + pat.len() <= c.len() {
        if c[i..i + pat.len()] != pat[..] {
            i += 1;
            continue;
        }
        let start = i;
        let mut j = i + pat.len();
        // Further attributes.
        loop {
            while j < c.len() && c[j].is_whitespace() {
                j += 1;
            }
            if c.get(j) == Some(&'#') && c.get(j + 1) == Some(&'[') {
                let mut depth = 0i32;
                while j < c.len() {
                    match c[j] {
                        '[' => depth += 1,
                        ']' => {
                            depth -= 1;
                            if depth == 0 {
                                j += 1;
                                break;
                            }
                        }
                        _ => {}
                    }
                    j += 1;
                }
            } else {
                break;
            }
        }
        let item_start = j;
        // The item: up to `;` at depth 0, or through its balanced braces.
        let (mut paren, mut brace) = (0i32, 0i32);
        let mut end = c.len();
        while j < c.len() {
            match c[j] {
                '(' | '[' => paren += 1,
                ')' | ']' => paren -= 1,
                ';' if paren == 0 && brace == 0 => {
                    end = j + 1;
                    break;
                }
                '{' => brace += 1,
                '}' => {
                    brace -= 1;
                    if brace == 0 && paren == 0 {
                        end = j + 1;
                        break;
                    }
                }
                _ => {}
            }
            j += 1;
        }
        let item: String = c[item_start..end].iter().collect();
        if let Some(name) = mod_decl(&item) {
            test_file_mods.push(name);
        }
        blank(&mut c, start, end);
        i = end;
    }
    Stripped {
        code: c.into_iter().collect(),
        test_file_mods,
    }
}

/// The module name of a file-module declaration (`[attributes] [pub(…)] mod name;`).
fn mod_decl(stmt: &str) -> Option<String> {
    let body = stmt.trim().strip_suffix(';')?;
    let words: Vec<&str> = body.split_whitespace().collect();
    match words[..] {
        [.., "mod", name] if name.chars().all(|ch| ch.is_alphanumeric() || ch == '_') => {
            Some(name.to_owned())
        }
        _ => None,
    }
}

/// Names of the `mod x;` declarations (modules in their own files) of `code`.
fn file_mods(code: &str) -> Vec<String> {
    code.split_inclusive([';', '{', '}'])
        .filter_map(mod_decl)
        .collect()
}

/// The file of module `name` declared in `file`: beside it for crate roots and `mod.rs`,
/// else in the folder named after it; `name.rs` or `name/mod.rs`, whichever exists in `files`.
fn module_file(
    file: &Path,
    name: &str,
    crate_roots: &BTreeSet<PathBuf>,
    files: &[PathBuf],
) -> Option<PathBuf> {
    let parent = file.parent().unwrap_or(Path::new(""));
    let stem = file.file_stem()?.to_string_lossy();
    let dir = if crate_roots.contains(file) || stem == "mod" {
        parent.to_path_buf()
    } else {
        parent.join(&*stem)
    };
    [
        dir.join(format!("{name}.rs")),
        dir.join(name).join("mod.rs"),
    ]
    .into_iter()
    .find(|p| files.contains(p))
}

/// The files among `files` that are test code: `#[cfg(test)] mod x;` modules and every module
/// declared inside one (to a fixpoint).
fn test_module_files(
    files: &[PathBuf],
    crate_roots: &BTreeSet<PathBuf>,
    source: impl Fn(&Path) -> String,
) -> BTreeSet<PathBuf> {
    let parsed: Vec<(PathBuf, Stripped)> = files
        .iter()
        .map(|f| (f.clone(), strip_cfg_test_items(&code_only(&source(f)))))
        .collect();
    let mut test = BTreeSet::new();
    for (f, s) in &parsed {
        for m in &s.test_file_mods {
            if let Some(p) = module_file(f, m, crate_roots, files) {
                test.insert(p);
            }
        }
    }
    loop {
        let before = test.len();
        for (f, s) in &parsed {
            if test.contains(f) {
                for m in file_mods(&s.code) {
                    if let Some(p) = module_file(f, &m, crate_roots, files) {
                        test.insert(p);
                    }
                }
            }
        }
        if test.len() == before {
            return test;
        }
    }
}

/// Occurrences of the keyword `unsafe` (a whole identifier) in code.
fn count_unsafe(code: &str) -> usize {
    let ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    code.match_indices("unsafe")
        .filter(|(i, _)| {
            let before = code[..*i].chars().next_back();
            let after = code[i + "unsafe".len()..].chars().next();
            !before.is_some_and(ident) && !after.is_some_and(ident)
        })
        .count()
}

/// Differences between the `unsafe` counts found per file and the allowlist.
fn unsafe_mismatches(
    found: &BTreeMap<PathBuf, usize>,
    allow: &[(&str, usize, &str)],
) -> Vec<String> {
    let mut problems = Vec::new();
    for (file, &n) in found {
        match allow.iter().find(|(p, _, _)| Path::new(p) == file) {
            None => problems.push(format!(
                "{}: {n} unsafe, not in the allowlist",
                file.display()
            )),
            Some((_, want, why)) if *want != n => problems.push(format!(
                "{}: {n} unsafe, the allowlist says {want} ({why})",
                file.display()
            )),
            Some(_) => {}
        }
    }
    for (p, want, why) in allow {
        if !found.contains_key(Path::new(p)) {
            problems.push(format!(
                "{p}: allowlisted for {want} unsafe ({why}) but has none (moved? update the table)"
            ));
        }
    }
    problems
}

/// Subcommands listed in clap's help (`Commands:` section), without `help`.
fn subcommands(help: &str) -> Vec<String> {
    let mut lines = help.lines().skip_while(|l| l.trim() != "Commands:");
    lines.next();
    lines
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|s| *s != "help")
        .map(str::to_owned)
        .collect()
}

/// `bin sub` strings that do not occur in the README.
fn missing_in_readme(readme: &str, bin: &str, subs: &[String]) -> Vec<String> {
    subs.iter()
        .map(|s| format!("{bin} {s}"))
        .filter(|needle| !readme.contains(needle.as_str()))
        .collect()
}

/// Members (not exempt) whose folder (relative to `root`) has no non-empty README.md.
fn missing_readmes(root: &Path, members: &[Member], exempt: &[(&str, &str)]) -> Vec<String> {
    members
        .iter()
        .filter(|m| !exempt.iter().any(|(n, _)| *n == m.name))
        .filter(|m| {
            std::fs::metadata(root.join(&m.dir).join("README.md"))
                .map(|md| md.len() == 0)
                .unwrap_or(true)
        })
        .map(|m| format!("{} ({}/README.md)", m.name, m.dir.display()))
        .collect()
}

/// Lines of `src` before its first `#[cfg(test)]` (in code, not in a comment or string); the
/// whole file when it has none.
fn lines_before_tests(src: &str) -> usize {
    let code = code_only(src);
    code.lines()
        .position(|l| l.trim_start().starts_with(CFG_TEST))
        .unwrap_or_else(|| code.lines().count())
}

// ---------------------------------------------------------------------------------------------
// The checkers on planted bad cases: each rule can fail.
// ---------------------------------------------------------------------------------------------

mod checkers {
    use super::*;

    #[test]
    fn forbidden_crates_are_found_in_tree_output() {
        let tree = "cloudloop-player v0.1.0 (/w/player)\nclap v4.5.1\nrayon v1.10.0 (*)\n\
                    clap_builder v4.5.1\n";
        assert_eq!(
            forbidden_in_tree(tree, &["clap", "png", "rayon"]),
            ["clap", "rayon"]
        );
        // Prefixes of other names do not count.
        assert!(forbidden_in_tree("clap_lex v0.7.0\n", &["clap"]).is_empty());
    }

    #[test]
    fn comments_strings_and_chars_are_not_code() {
        let src = r##"// unsafe in a comment
/* unsafe /* nested */ unsafe */ fn f<'a>(x: &'a str) -> char {
    let s = "unsafe \" unsafe"; let r = r#"unsafe "quoted" unsafe"#;
    let b = b"unsafe"; let q = '\''; let c = 'u'; let e = '\\';
    unsafe { g() }
}
"##;
        let code = code_only(src);
        assert_eq!(code.lines().count(), src.lines().count(), "{code}");
        assert_eq!(count_unsafe(&code), 1, "{code}");
        assert!(code.contains("fn f<'a>(x: &'a str)"), "{code}");
        assert_eq!(
            count_unsafe("unsafe_code unsafe_op_in_unsafe_fn not_unsafe"),
            0
        );
        assert_eq!(count_unsafe("unsafe fn a() {} unsafe impl X for Y {}"), 2);
    }

    #[test]
    fn cfg_test_items_are_skipped_and_their_files_found() {
        let src = "fn a() { unsafe { x() } }\n#[cfg(test)]\nmod tests {\n    fn t(v: [u8; 2]) { \
                   unsafe { y() } }\n}\n#[cfg(test)]\n#[path = \"t.rs\"]\npub(crate) mod more;\n\
                   mod real;\nfn b() {}\n";
        let s = strip_cfg_test_items(&code_only(src));
        assert_eq!(count_unsafe(&s.code), 1, "{}", s.code);
        assert_eq!(s.test_file_mods, ["more"]);
        assert!(s.code.contains("fn b()") && s.code.contains("mod real;"));
        assert_eq!(file_mods(&s.code), ["real"]);
        let whole = strip_cfg_test_items("#![cfg(test)]\nunsafe fn x() {}\n");
        assert_eq!(count_unsafe(&whole.code), 0);

        // src/lib.rs declares `mod a;` and `#[cfg(test)] mod tests;`; src/tests.rs declares
        // `mod helpers;` -> tests.rs and tests/helpers.rs are test files, a.rs is not.
        let files: Vec<PathBuf> = [
            "x/src/lib.rs",
            "x/src/a.rs",
            "x/src/tests.rs",
            "x/src/tests/helpers.rs",
        ]
        .iter()
        .map(PathBuf::from)
        .collect();
        let roots: BTreeSet<PathBuf> = [PathBuf::from("x/src/lib.rs")].into();
        let test = test_module_files(&files, &roots, |f| {
            match f.to_str().unwrap() {
                "x/src/lib.rs" => "mod a;\n#[cfg(test)]\nmod tests;\n",
                "x/src/tests.rs" => "mod helpers;\n",
                _ => "",
            }
            .to_owned()
        });
        let want: BTreeSet<PathBuf> = [
            PathBuf::from("x/src/tests.rs"),
            PathBuf::from("x/src/tests/helpers.rs"),
        ]
        .into();
        assert_eq!(test, want);
    }

    #[test]
    fn unsafe_allowlist_mismatches_are_reported() {
        let allow = [("a.rs", 1, "map"), ("b.rs", 2, "signals")];
        let ok: BTreeMap<PathBuf, usize> = [("a.rs".into(), 1), ("b.rs".into(), 2)].into();
        assert!(unsafe_mismatches(&ok, &allow).is_empty());
        let bad: BTreeMap<PathBuf, usize> = [("a.rs".into(), 2), ("c.rs".into(), 1)].into();
        let p = unsafe_mismatches(&bad, &allow);
        assert_eq!(p.len(), 3, "{p:?}");
        assert!(p[0].contains("a.rs: 2 unsafe, the allowlist says 1"));
        assert!(p[1].contains("c.rs: 1 unsafe, not in the allowlist"));
        assert!(p[2].contains("b.rs: allowlisted"));
    }

    #[test]
    fn subcommands_come_from_clap_help_and_must_be_in_the_readme() {
        let help = "Tool\n\nUsage: tool <COMMAND>\n\nCommands:\n  stream   Stream\n  render   \
                    Render\n  help     Print this message\n\nOptions:\n  -h, --help  Print help\n";
        let subs = subcommands(help);
        assert_eq!(subs, ["stream", "render"]);
        assert!(subcommands("usage: bench [--quick]\n  --quick  fast\n").is_empty());
        let readme = "```\ntool stream PKG\n```\n";
        assert_eq!(missing_in_readme(readme, "tool", &subs), ["tool render"]);
    }

    #[test]
    fn members_without_readme_are_reported() {
        let members = [
            Member {
                name: "cloudloop-player".into(),
                dir: "player".into(),
            },
            Member {
                name: "planted".into(),
                dir: "no-such-folder".into(),
            },
            Member {
                name: "cloudloop-tests".into(),
                dir: "tests".into(),
            },
        ];
        assert_eq!(
            missing_readmes(&root(), &members, README_EXEMPT),
            ["planted (no-such-folder/README.md)"]
        );
    }

    #[test]
    fn lines_are_counted_up_to_the_tests() {
        let body = "fn a() {}\n".repeat(3);
        assert_eq!(
            lines_before_tests(&format!("{body}#[cfg(test)]\nmod tests {{}}\n")),
            3
        );
        assert_eq!(lines_before_tests(&body), 3);
        // A #[cfg(test)] inside a string or comment is not the tests.
        let src = format!("// #[cfg(test)]\nconst S: &str = \"\n#[cfg(test)]\";\n{body}");
        assert_eq!(lines_before_tests(&src), 6);
    }
}
