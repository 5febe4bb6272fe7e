//! Feature encoding, decoding, contacts and mirroring on real data set clips.

use flexmogen::io::dataset;
use flexmogen::motion::features::{self, FEATURE_DIM};
use flexmogen::motion::mirror::{mirror, mirror_point, MirrorTable};
use flexmogen::motion::{rig, Motion};
use std::path::{Path, PathBuf};

fn fixtures() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir("tests/fixtures/bandai")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    v.sort();
    assert!(v.len() >= 6);
    v
}

fn load(name: &str) -> Motion {
    dataset::load_clip(&Path::new("tests/fixtures/bandai").join(name)).unwrap()
}

/// Mean and max joint position error between two clips of equal size.
fn position_error(a: &Motion, b: &Motion) -> (f32, f32) {
    let (pa, pb) = (a.world_positions(), b.world_positions());
    assert_eq!(pa.len(), pb.len());
    let errs: Vec<f32> = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (*x - *y).length())
        .collect();
    (
        errs.iter().sum::<f32>() / errs.len() as f32,
        errs.iter().cloned().fold(0.0, f32::max),
    )
}

#[test]
fn dataset_skeleton_loads_onto_rig_exactly() {
    for p in fixtures() {
        let raw = flexmogen::io::bvh::read_file(&p).unwrap().motion;
        let m = dataset::load_clip(&p).unwrap();
        assert_eq!(m.num_joints(), rig::NUM_JOINTS);
        assert_eq!(m.fps, 30.0);
        let (pr, pm) = (raw.world_positions(), m.world_positions());
        for f in 0..m.num_frames() {
            for (j, name) in rig::joint_names().enumerate() {
                let r = raw.skeleton.index_of(name).unwrap();
                let d = (pr[f * raw.num_joints() + r] - pm[f * rig::NUM_JOINTS + j]).length();
                assert!(d < 1e-3, "{p:?} frame {f} {name}: {d}");
            }
        }
    }
}

#[test]
fn feature_round_trip_reproduces_positions() {
    for p in fixtures() {
        let m = dataset::load_clip(&p).unwrap();
        let feats = features::encode(&m).unwrap();
        assert_eq!(feats.data.len(), m.num_frames() * FEATURE_DIM);
        let back = features::decode(&feats, m.fps, features::root_start(&m, 0)).unwrap();
        let (mean, max) = position_error(&m, &back);
        assert!(mean <= 0.5 && max <= 2.0, "{p:?}: mean {mean} max {max}");
        // Far tighter than the bound in practice: only float rounding is lost.
        assert!(max < 0.05, "{p:?}: max {max}");
    }
}

#[test]
fn decode_rejects_nan_and_bad_shapes() {
    let m = load("dataset-2_run_active_001.bvh");
    let mut f = features::encode(&m).unwrap();
    f.data[FEATURE_DIM * 3 + 10] = f32::NAN;
    let e = features::decode(&f, 30.0, Default::default()).unwrap_err();
    assert!(e.to_string().contains("row 3"), "{e}");
    let bad = features::Features {
        data: vec![0.0; 10],
        frames: 1,
    };
    assert!(features::decode(&bad, 30.0, Default::default()).is_err());
}

#[test]
fn walking_has_alternating_foot_contacts() {
    let m = load("dataset-2_walk_elderly_002.bvh");
    let f = features::encode(&m).unwrap();
    let n = f.frames;
    let (mut l, mut r, mut both_off) = (0, 0, 0);
    for i in 0..n {
        let row = f.row(i);
        let (cl, cr) = (
            row[features::CONTACTS] > 0.5,
            row[features::CONTACTS + 1] > 0.5,
        );
        l += cl as usize;
        r += cr as usize;
        both_off += (!cl && !cr) as usize;
    }
    let (fl, fr) = (l as f32 / n as f32, r as f32 / n as f32);
    // A walk spends a good part of each cycle on each foot, and rarely has both feet in the air.
    assert!(
        (0.25..0.9).contains(&fl) && (0.25..0.9).contains(&fr),
        "left {fl} right {fr}"
    );
    assert!(
        (both_off as f32 / n as f32) < 0.2,
        "both feet off in {both_off} of {n}"
    );
}

fn total_turn(m: &Motion) -> f32 {
    let f = features::encode(m).unwrap();
    (0..f.frames - 1)
        .map(|i| f.row(i)[features::ROOT_ANG_VEL])
        .sum()
}

#[test]
fn mirroring_twice_is_identity_and_reflects_positions() {
    let table = MirrorTable::model();
    for p in fixtures() {
        let m = dataset::load_clip(&p).unwrap();
        let once = mirror(&m, &table);
        let twice = mirror(&once, &table);
        for (a, b) in m.rotations.iter().zip(&twice.rotations) {
            assert!(
                (*a - *b).length().min((*a + *b).length()) < 1e-4,
                "{p:?}: {a} vs {b}"
            );
        }
        for (a, b) in m.translations.iter().zip(&twice.translations) {
            assert!((*a - *b).length() < 1e-4, "{p:?}");
        }
        let (pm, po) = (m.world_positions(), once.world_positions());
        for f in 0..m.num_frames() {
            for j in 0..rig::NUM_JOINTS {
                let s = table.swap[j];
                let d = (po[f * rig::NUM_JOINTS + j] - mirror_point(pm[f * rig::NUM_JOINTS + s]))
                    .length();
                assert!(d < 1e-3, "{p:?} frame {f} joint {j}: {d}");
            }
        }
    }
}

#[test]
fn mirrored_left_turn_turns_right() {
    let left = load("dataset-2_walk-turn-left_normal_001.bvh");
    let right = load("dataset-2_walk-turn-right_normal_001.bvh");
    let (tl, tr) = (total_turn(&left), total_turn(&right));
    // Heading is measured counter-clockwise seen from above: a left turn increases it.
    assert!(tl > 1.0, "left turn: {tl} rad");
    assert!(tr < -1.0, "right turn: {tr} rad");
    let mirrored = total_turn(&mirror(&left, &MirrorTable::model()));
    assert!((mirrored + tl).abs() < 1e-2, "mirrored {mirrored} vs {tl}");
}

#[test]
fn mirrored_rotations_stay_in_distribution() {
    // A wrong twist choice shows up as ~180° flips of whole joints; a right one keeps each joint's mirrored
    // rotation close to its partner's in a symmetric motion (the walk, averaged over the clip).
    let m = load("dataset-2_walk_elderly_002.bvh");
    let mm = mirror(&m, &MirrorTable::model());
    let fa = features::encode(&m).unwrap();
    let fb = features::encode(&mm).unwrap();
    let mean = |f: &features::Features, c: usize| {
        (0..f.frames).map(|i| f.row(i)[c]).sum::<f32>() / f.frames as f32
    };
    for j in 1..rig::NUM_JOINTS {
        let (a, b): (Vec<f32>, Vec<f32>) = (0..6)
            .map(|k| {
                (
                    mean(&fa, features::ROTATIONS + 6 * j + k),
                    mean(&fb, features::ROTATIONS + 6 * j + k),
                )
            })
            .unzip();
        let d: f32 = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(d < 0.5, "joint {j}: mean 6D distance {d}");
    }
}
