//! `cargo fuzz run package`: open arbitrary bytes as a package, then decode, read and verify
//! everything it exposes. The body lives in `cloudloop_fuzz::exercise` so the regression test in
//! format/tests/regressions.rs runs exactly the same checks on the committed inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    cloudloop_fuzz::exercise(data);
});
