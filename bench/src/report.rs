//! The printed table: sections of `label  value` rows, goal rows with their verdict, and the
//! goal summary at the end. Everything is printed as soon as it is measured, through
//! cloudloop-cli's non-panicking stdout ([`cloudloop_cli::output::print_stdout`]): a closed
//! stdout (`| head`) drops the rest quietly, a failing one (`> /dev/full`) is kept as the
//! run's error ([`Report::take_write_error`]).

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
    /// The first failure to write stdout (not a closed one).
    write_error: Option<anyhow::Error>,
}

impl Report {
    /// Prints `text` (flushed); keeps the first write failure for [`Report::take_write_error`].
    pub fn out(&mut self, text: &str) {
        if let Err(e) = cloudloop_cli::output::print_stdout(text) {
            self.write_error.get_or_insert(e);
        }
    }

    /// The first stdout failure of the run, if any.
    pub fn take_write_error(&mut self) -> Option<anyhow::Error> {
        self.write_error.take()
    }

    pub fn section(&mut self, title: &str) {
        self.section = title.to_string();
        self.out(&format!("\n== {title}\n"));
    }

    pub fn row(&mut self, label: &str, value: impl AsRef<str>) {
        self.out(&format!("  {label:<46} {}\n", value.as_ref()));
    }

    pub fn note(&mut self, text: impl AsRef<str>) {
        let mut s = String::new();
        for line in text.as_ref().lines() {
            s.push_str(&format!("  {line}\n"));
        }
        self.out(&s);
    }

    /// A goal row: `measured` against `target`, verdict `met`.
    pub fn goal(&mut self, what: &str, measured: String, target: &str, met: bool) {
        self.out(&format!(
            "  {what:<46} {measured}   [goal {target}: {}]\n",
            if met { "MET" } else { "MISSED" }
        ));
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
            self.out(&format!(
                "  {:<7} {:<52} {}  (goal {})\n",
                if g.met { "MET" } else { "MISSED" },
                format!("{}: {}", short(&g.section), g.what),
                g.measured,
                g.target
            ));
        }
        self.out(&format!("  {met} of {} goals met\n", self.goals.len()));
    }
}

fn short(section: &str) -> &str {
    section.split([':', '(']).next().unwrap_or(section).trim()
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
