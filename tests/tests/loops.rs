//! End to end: `cloudloop-play loop` on both shipped samples, baked by `cloudloop-bake`: a loop of L = n frames (and impossible lengths) with its JSON report, trace and npy frames.

use cloudloop_tests::*;

#[test]
fn both_samples_loop_seamlessly_at_their_length() {
    let dir = tempdir();
    for (name, n) in [("mantaflow-steady", 60u64), ("mantaflow-plume", 45)] {
        let pkg = dir.path().join(format!("{name}.cloudloop"));
        let p = pkg.to_str().unwrap();
        run_ok(
            "cloudloop-bake",
            &[sample(name).to_str().unwrap(), "-o", p, "-q"],
        );
        let trace = dir.path().join(format!("{name}.jsonl"));
        let out = dir.path().join(name);
        let l = n.to_string();
        let json = run_ok(
            "cloudloop-play",
            &[
                "loop",
                p,
                "--length",
                &l,
                "--json",
                "--trace",
                trace.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        );
        let j: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(j["requested"], n, "{name}: {j}");
        assert_eq!(j["length"], n, "{name}: {j}");
        let leaps = j["leaps"].as_array().unwrap();
        assert!(!leaps.is_empty(), "{name}: a loop needs a leap back");
        let max = leaps
            .iter()
            .map(|x| x["cost"].as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(max, j["max_cost"].as_f64().unwrap());
        let sum: f64 = leaps.iter().map(|x| x["cost"].as_f64().unwrap()).sum();
        assert!((sum - j["total_cost"].as_f64().unwrap()).abs() <= 1e-9 * sum.max(1.0));
        let lines = std::fs::read_to_string(&trace).unwrap();
        let specs: Vec<serde_json::Value> = lines
            .lines()
            .map(|x| serde_json::from_str(x).unwrap())
            .collect();
        assert_eq!(specs.len() as u64, n, "{name}: one period");
        let real = specs.iter().filter(|s| s["b"].is_null()).count() as f64 / n as f64;
        assert_eq!(real, j["real_frames"].as_f64().unwrap());
        // Across the wrap: the last frame continues into frame 0 as the contract says: either
        // frame 0 is the landing of a leap whose crossfade ends at the last frame, or plain
        // frames follow each other.
        let (last, first) = (&specs[n as usize - 1], &specs[0]);
        assert!(first["b"].is_null(), "{name}: frame 0 is a landing");
        if last["b"].is_null() {
            assert_eq!(
                last["a"].as_u64().unwrap() + 1,
                first["a"].as_u64().unwrap()
            );
        } else {
            assert_eq!(
                last["b"].as_u64().unwrap() + 1,
                first["a"].as_u64().unwrap()
            );
        }
        for l in [0, n - 1] {
            assert!(out.join(format!("density_{l:06}.npy")).is_file());
            assert!(out.join(format!("attenuation_{l:06}.npy")).is_file());
        }
        assert!(!out.join(format!("density_{n:06}.npy")).exists());
        // An impossible length: exit 1 naming the package and the nearest lengths.
        let e = run_err(
            "cloudloop-play",
            &["loop", p, "--length", &(n + 1).to_string()],
        );
        assert!(
            e.contains(p) && e.contains("nearest achievable length"),
            "{e}"
        );
    }
}
