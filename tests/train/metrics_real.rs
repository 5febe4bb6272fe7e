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
