//! include/cloudloop.h is what cbindgen generates from the crate: regenerate it with
//! `CLOUDLOOP_UPDATE_GOLDEN=1 cargo test -p cloudloop-ffi --test header` after changing the
//! ABI (the variable that regenerates every golden file of the project).

use std::path::Path;

#[test]
fn committed_header_is_what_cbindgen_generates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_crate(dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header");
    let mut fresh = Vec::new();
    bindings.write(&mut fresh);
    let fresh = String::from_utf8(fresh).expect("UTF-8 header");
    let path = dir.join("include/cloudloop.h");
    if std::env::var_os("CLOUDLOOP_UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, &fresh).expect("write include/cloudloop.h");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == fresh,
        "{} is stale: regenerate it with `CLOUDLOOP_UPDATE_GOLDEN=1 cargo test -p cloudloop-ffi \
         --test header` and commit it",
        path.display()
    );
    for name in [
        "cl_package_open",
        "cl_package_close",
        "cl_package_frames",
        "cl_package_dims",
        "cl_package_get_info",
        "cl_package_source_plane",
        "cl_player_new",
        "cl_player_new_with",
        "cl_player_next",
        "cl_player_next_f32",
        "cl_player_free",
        "cl_last_error",
    ] {
        assert!(
            fresh.contains(&format!(" {name}(")),
            "{name} missing from the header"
        );
    }
}
