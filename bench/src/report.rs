//! The printed table: sections of `label  value` rows, goal rows with their verdict, and the
//! goal summary at the end. Everything is printed as soon as it is measured.

use std::io::Write;

#[derive(Debug, Clone)]
pub struct Goal {
    pub section: String,
    pub what: String,
    pub measured: String,
    pub target: String,
    pub met: bool,
}

#[derive(Debug, Default)]
pub struct Report {
    section: String,
    pub goals: Vec<Goal>,
}

impl Report {
    pub fn section(&mut self, title: &str) {
        self.section = title.to_string();
        println!();
        println!("== {title}");
        flush();
    }

    pub fn row(&mut self, label: &str, value: impl AsRef<str>) {
        println!("  {label:<46} {}", value.as_ref());
        flush();
    }

    pub fn note(&mut self, text: impl AsRef<str>) {
        for line in text.as_ref().lines() {
            println!("  {line}");
        }
        flush();
    }

    /// A goal row: `measured` against `target`, verdict `met`.
    pub fn goal(&mut self, what: &str, measured: String, target: &str, met: bool) {
        println!(
            "  {what:<46} {measured}   [goal {target}: {}]",
            if met { "MET" } else { "MISSED" }
        );
        flush();
        self.goals.push(Goal {
            section: self.section.clone(),
            what: what.to_string(),
            measured,
            target: target.to_string(),
            met,
        });
    }

    pub fn summary(&mut self) {
        self.section("goals");
        let met = self.goals.iter().filter(|g| g.met).count();
        for g in self.goals.clone() {
            println!(
                "  {:<7} {:<52} {}  (goal {})",
                if g.met { "MET" } else { "MISSED" },
                format!("{}: {}", short(&g.section), g.what),
                g.measured,
                g.target
            );
        }
        println!("  {met} of {} goals met", self.goals.len());
        flush();
    }
}

fn short(section: &str) -> &str {
    section.split([':', '(']).next().unwrap_or(section).trim()
}

fn flush() {
    let _ = std::io::stdout().flush();
}

/// `1234567` → `1.18 MiB` style sizes.
pub fn mib(bytes: f64) -> String {
    if bytes >= 1024.0 * 1024.0 * 1024.0 {
        format!("{:.2} GiB", bytes / (1024.0 * 1024.0 * 1024.0))
    } else if bytes >= 1024.0 * 1024.0 {
        format!("{:.1} MiB", bytes / (1024.0 * 1024.0))
    } else {
        format!("{:.1} KiB", bytes / 1024.0)
    }
}

/// Seconds as `12.3 ms` / `1.23 s` / `45 µs`.
pub fn secs(s: f64) -> String {
    if s >= 1.0 {
        format!("{s:.2} s")
    } else if s >= 1e-3 {
        format!("{:.2} ms", s * 1e3)
    } else {
        format!("{:.1} µs", s * 1e6)
    }
}
