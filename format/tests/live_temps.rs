//! [`remove_live_temps`] removes every uncommitted temporary file of the process. Alone in its
//! own test binary: it would remove the temporary files of tests running beside it.

use std::io::Write;

use cloudloop_format::atomic::{remove_live_temps, AtomicFile};

#[test]
fn live_temps_are_removed_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("big.bin");
    let mut f = AtomicFile::create(&p).unwrap();
    f.write_all(b"partial").unwrap();
    let tmp = f.temp_path().to_path_buf();
    assert!(tmp.exists());
    {
        let r = remove_live_temps();
        assert_eq!(r.removed, vec![tmp.clone()]);
    }
    assert!(!tmp.exists());
    assert!(f.commit().is_err(), "its temporary file is gone");
    assert!(!p.exists());
    // Committed and dropped files leave the registry.
    AtomicFile::create(&p).unwrap().commit().unwrap();
    drop(AtomicFile::create(dir.path().join("dropped.bin")).unwrap());
    cloudloop_format::atomic::check_target(dir.path().join("checked.bin")).unwrap();
    assert!(remove_live_temps().removed.is_empty());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}
