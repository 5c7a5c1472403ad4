//! SIGINT, SIGTERM and SIGHUP: remove the temporary files of unfinished outputs, then die of the
//! signal, so the exit status is 128 + n for the shell (and make/ninja see the interruption).
//!
//! [`install`] starts one thread that waits for the three signals through `signal-hook`'s
//! iterator (its handler only writes to a self-pipe; everything else runs on that ordinary
//! thread, no `unsafe` here). On a signal the thread calls
//! [`cloudloop_format::atomic::remove_live_temps`] (which also keeps any new temporary file
//! from being created or committed), then restores the default action and raises the signal
//! again (`signal_hook::low_level::emulate_default_handler`). Called by [`crate::main`].

/// The signals that end a command after cleaning up.
#[cfg(unix)]
pub const SIGNALS: [i32; 3] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
];

/// Install the handling described in the module docs (once per process; later calls and
/// non-Unix systems do nothing). A failure to install is reported on stderr and otherwise
/// ignored: the command still runs, only without the cleanup.
pub fn install() {
    #[cfg(unix)]
    {
        use std::sync::Once;
        static ONCE: Once = Once::new();
        ONCE.call_once(|| {
            let mut signals = match signal_hook::iterator::Signals::new(SIGNALS) {
                Ok(s) => s,
                Err(e) => {
                    crate::output::print_stderr(&format!(
                        "warning: cannot install the signal handlers ({e}): an interrupted \
                         command may leave a temporary file\n"
                    ));
                    return;
                }
            };
            let spawned = std::thread::Builder::new()
                .name("signals".into())
                .spawn(move || {
                    if let Some(sig) = signals.forever().next() {
                        let _held = cloudloop_format::atomic::remove_live_temps();
                        let _ = signal_hook::low_level::emulate_default_handler(sig);
                        // Not reached when the default action ends the process.
                        std::process::exit(128 + sig);
                    }
                });
            if let Err(e) = spawned {
                crate::output::print_stderr(&format!(
                    "warning: cannot start the signal thread ({e}): an interrupted command may \
                     leave a temporary file\n"
                ));
            }
        });
    }
}
