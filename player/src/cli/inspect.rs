//! `inspect` and `verify`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use cloudloop_cli::output::print_stdout;
use cloudloop_format::{Inspection, Package};

#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// The package.
    pub package: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct VerifyArgs {
    /// The package.
    pub package: PathBuf,
}

pub fn inspect(a: &InspectArgs) -> Result<ExitCode> {
    let pkg = Package::open(&a.package)?;
    let ins = Inspection::of(&pkg);
    if a.json {
        let s = serde_json::to_string_pretty(&ins).context("cannot encode the inspection")?;
        print_stdout(&format!("{s}\n"))?;
    } else {
        print_stdout(&ins.to_text())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Exit 0 only when every checksum matches. A package so damaged that it cannot be opened
/// (header, section table, metadata, transitions, distances, chunk index) fails at the first
/// problem, which the error names; frame data and padding are checked place by place.
pub fn verify(a: &VerifyArgs) -> Result<ExitCode> {
    let pkg = Package::open(&a.package)?;
    let rep = pkg.verify()?;
    let name = a.package.display();
    if rep.is_intact() {
        print_stdout(&format!(
            "{name}: intact, {} sections, {} chunks, {} bytes checked\n",
            rep.sections_checked, rep.chunks_checked, rep.bytes_checked
        ))?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut text = String::new();
    for d in &rep.damage {
        text.push_str(&format!(
            "{name}: damaged: {} (bytes {}..{}): {}\n",
            d.what, d.offset, d.end, d.reason
        ));
    }
    print_stdout(&text)?;
    anyhow::bail!(
        "{name}: {} damaged place(s) ({} sections, {} chunks, {} bytes checked)",
        rep.damage.len(),
        rep.sections_checked,
        rep.chunks_checked,
        rep.bytes_checked
    )
}
