//! The metrics on real motion: captured clips barely skate; a clip dragged along the ground does.

use flexmogen::io::dataset;
use flexmogen::train::metrics::foot_skating_ratio;

#[test]
fn real_clips_barely_skate_and_sliding_ones_do() {
    for name in [
        "dataset-2_walk_elderly_002.bvh",
        "dataset-2_run_active_001.bvh",
        "dataset-2_walk-turn-left_normal_001.bvh",
    ] {
        let m =
            dataset::load_clip(&std::path::Path::new("tests/fixtures/bandai").join(name)).unwrap();
        let r = foot_skating_ratio(&m);
        eprintln!("{name}: foot skating {r:.3}");
        // Capture itself sits near 0.07 on walks (toe-off and heel strike slide the toe near the floor).
        assert!(r < 0.10, "{name}: {r}");
        // Slide the whole body 4 cm per frame: every grounded frame now skates.
        let mut slid = m.clone();
        for f in 0..slid.num_frames() {
            slid.translations_mut(f)[0].x += 4.0 * f as f32;
        }
        let s = foot_skating_ratio(&slid);
        assert!(s > r + 0.3, "{name}: {s} vs {r}");
    }
}

/// Motion quality on captured clips: smooth, periodic gaits with planted feet; the same clip with a
/// frame-to-frame shake reads as jittery, and `flexmogen quality` reports the same numbers.
#[test]
fn capture_is_smooth_and_periodic_and_a_shake_is_seen() {
    use flexmogen::train::motion_quality::measure;
    for name in [
        "dataset-2_walk_elderly_002.bvh",
        "dataset-2_run_active_001.bvh",
    ] {
        let path = std::path::Path::new("tests/fixtures/bandai").join(name);
        let m = dataset::load_clip(&path).unwrap();
        let q = measure(&m);
        eprintln!("{name}: {q:?}");
        assert!(q.jerk < 2.5, "{name}: {q:?}");
        assert!(q.high_frequency < 0.03, "{name}: {q:?}");
        assert!(q.periodicity.unwrap() > 0.7, "{name}: {q:?}");
        assert!(q.slide.unwrap() < 0.3, "{name}: {q:?}");
        let mut shaky = m.clone();
        for f in 0..shaky.num_frames() {
            shaky.translations_mut(f)[0].z += if f % 2 == 0 { 0.8 } else { -0.8 };
        }
        let s = measure(&shaky);
        assert!(s.jerk > q.jerk + 4.0, "{name}: {s:?}");
        // A run's capture already has a 0.025 share above 6 Hz (footfalls); the shake adds ~0.1.
        assert!(s.high_frequency > q.high_frequency + 0.08, "{name}: {s:?}");

        let out = std::process::Command::new(env!("CARGO_BIN_EXE_flexmogen"))
            .args(["quality", "--json"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let jerk = v["quality"]["jerk"].as_f64().unwrap();
        // The CLI retargets the file onto the model skeleton (the data set's own, so nothing moves).
        assert!(
            (jerk - q.jerk as f64).abs() < 0.05 * q.jerk as f64 + 1e-3,
            "{jerk} vs {q:?}"
        );
    }
}
