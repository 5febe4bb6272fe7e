//! Foot-contact cleanup on real clips: a walk made to glide is pinned back to the floor, the rest of
//! the body does not move, the legs keep their lengths and the feet their orientation.

use flexmogen::io::dataset;
use flexmogen::motion::features;
use flexmogen::motion::foot_lock::clean_up;
use flexmogen::motion::rig;
use flexmogen::train::metrics::foot_skating_ratio;

fn clip(name: &str) -> flexmogen::motion::Motion {
    dataset::load_clip(&std::path::Path::new("tests/fixtures/bandai").join(name)).unwrap()
}

/// The clip decoded from its own features (model skeleton, root at the origin), as generation returns it.
fn decoded(name: &str) -> (features::Features, flexmogen::motion::Motion) {
    let f = features::encode(&clip(name)).unwrap();
    let m = features::decode(&f, 30.0, Default::default()).unwrap();
    (f, m)
}

#[test]
fn a_gliding_walk_is_pinned_and_nothing_but_the_legs_moves() {
    for name in [
        "dataset-2_walk_elderly_002.bvh",
        "dataset-2_walk-turn-left_normal_001.bvh",
        "dataset-2_run_active_001.bvh",
    ] {
        let (f, m) = decoded(name);
        // Sway the body 12 cm back and forth every 16 frames (up to 4.7 cm per frame): planted feet now
        // slide under it the way decoded motion jitters.
        let mut glide = m.clone();
        for k in 0..glide.num_frames() {
            let phase = k as f32 * std::f32::consts::TAU / 16.0;
            glide.translations_mut(k)[rig::HIPS] += glam::Vec3::new(12.0 * phase.sin(), 0.0, 0.0);
        }
        let before = foot_skating_ratio(&glide);
        let mut fixed = glide.clone();
        let report = clean_up(&mut fixed, &f);
        let after = foot_skating_ratio(&fixed);
        eprintln!("{name}: skating {before:.3} -> {after:.3}, {report:?}");
        assert!(before > 0.2, "{name}: the glide should skate ({before})");
        assert!(after < 0.10, "{name}: {after}");
        assert!(report.planted > 0 && report.adjusted >= report.planted / 2);

        let (pg, pf) = (glide.world_positions(), fixed.world_positions());
        let j = rig::NUM_JOINTS;
        let leg_joints: Vec<usize> = rig::BodyPart::Legs.joints().to_vec();
        for k in 0..glide.num_frames() {
            for b in 0..j {
                let (a, c) = (pg[k * j + b], pf[k * j + b]);
                if leg_joints.contains(&b) {
                    // The pin never moves a foot further than the shift limit (plus the toe's lever).
                    assert!((a - c).length() < 40.0, "{name} frame {k} joint {b}");
                } else {
                    // The rest of the body only moves with the root's corrected path.
                    let shift = pf[k * j] - pg[k * j];
                    assert!(shift.y.abs() < 1e-4, "{name}: the root moved vertically");
                    assert!(
                        (c - a - shift).length() < 1e-3,
                        "{name}: joint {b} moved against the hips at frame {k}"
                    );
                }
            }
            for (hip, knee, ankle) in [
                (rig::UPPER_LEG_L, rig::LOWER_LEG_L, rig::FOOT_L),
                (rig::UPPER_LEG_R, rig::LOWER_LEG_R, rig::FOOT_R),
            ] {
                let len =
                    |p: &[glam::Vec3], a: usize, b: usize| (p[k * j + a] - p[k * j + b]).length();
                assert!((len(&pg, hip, knee) - len(&pf, hip, knee)).abs() < 1e-2);
                assert!((len(&pg, knee, ankle) - len(&pf, knee, ankle)).abs() < 1e-2);
            }
            let (wg, wf) = (glide.world_pose(k), fixed.world_pose(k));
            for foot in [rig::FOOT_L, rig::FOOT_R] {
                assert!(
                    wg.rotations[foot].dot(wf.rotations[foot]).abs() > 1.0 - 1e-4,
                    "{name}: foot {foot} turned at frame {k}"
                );
            }
        }
    }
}

#[test]
fn clean_capture_is_left_nearly_alone() {
    let (f, m) = decoded("dataset-2_walk_elderly_002.bvh");
    let mut fixed = m.clone();
    clean_up(&mut fixed, &f);
    let (a, b) = (m.world_positions(), fixed.world_positions());
    let moves: Vec<f32> = a.iter().zip(&b).map(|(x, y)| (*x - *y).length()).collect();
    let mean_move = moves.iter().sum::<f32>() / moves.len() as f32;
    let max_move = moves.iter().cloned().fold(0.0, f32::max);
    eprintln!("joint displacement on clean capture: mean {mean_move:.3} cm, max {max_move:.2} cm");
    assert!(mean_move < 2.0, "{mean_move}");
    assert!(foot_skating_ratio(&fixed) <= foot_skating_ratio(&m) + 1e-6);
}

/// `flexmogen generate` with the shipped model cleans up by default and not with `--no-foot-lock`; both
/// exports are the same sample, so only the legs and the root's path differ.
#[test]
fn generate_cleans_up_unless_asked_not_to() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(name);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_flexmogen"))
            .args([
                "generate",
                "--text",
                "a person walks forward",
                "--frames",
                "120",
            ])
            .args(["--steps", "10", "--seed", "3", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        flexmogen::io::bvh::read_file(&out).unwrap().motion
    };
    let (clean, raw) = (run("clean.bvh", &[]), run("raw.bvh", &["--no-foot-lock"]));
    let (sc, sr) = (foot_skating_ratio(&clean), foot_skating_ratio(&raw));
    eprintln!("generated walk: skating {sr:.3} raw, {sc:.3} cleaned up");
    assert!(sc < sr, "{sc} vs {sr}");
    let (pc, pr) = (clean.world_positions(), raw.world_positions());
    let j = clean.num_joints();
    for k in 0..clean.num_frames() {
        let (hc, hr) = (pc[k * j], pr[k * j]);
        let head = |p: &[glam::Vec3], h: glam::Vec3| p[k * j + rig::HEAD] - h;
        assert!((head(&pc, hc) - head(&pr, hr)).length() < 0.05, "frame {k}");
    }
}

/// The cleanup must not add shake: pins that take hold and let go along smoothsteps, contacts with
/// hysteresis and a low-passed root correction leave a jittery, gliding walk no jerkier than it was.
#[test]
fn cleanup_adds_no_jerk() {
    use flexmogen::train::motion_quality::measure;
    for name in [
        "dataset-2_walk_elderly_002.bvh",
        "dataset-2_walk-turn-left_normal_001.bvh",
        "dataset-2_run_active_001.bvh",
    ] {
        let (f, m) = decoded(name);
        let mut noisy = m.clone();
        let mut s = 7u32;
        for k in 0..noisy.num_frames() {
            let phase = k as f32 * std::f32::consts::TAU / 16.0;
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let jitter = ((s >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 1.5;
            noisy.translations_mut(k)[rig::HIPS] +=
                glam::Vec3::new(6.0 * phase.sin() + jitter, 0.0, jitter);
        }
        let mut fixed = noisy.clone();
        clean_up(&mut fixed, &f);
        let (raw, cleaned) = (measure(&noisy), measure(&fixed));
        eprintln!("{name}: jerk {:.3} -> {:.3}", raw.jerk, cleaned.jerk);
        assert!(
            cleaned.jerk <= raw.jerk * 1.02,
            "{name}: {raw:?} -> {cleaned:?}"
        );
        // And on clean capture the cleanup keeps capture's smoothness.
        let mut kept = m.clone();
        clean_up(&mut kept, &f);
        let (a, b) = (measure(&m).jerk, measure(&kept).jerk);
        assert!(
            b <= a * 1.10 + 0.02,
            "{name}: clean capture's jerk {a} -> {b}"
        );
    }
}
