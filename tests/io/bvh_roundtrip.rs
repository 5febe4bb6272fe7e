//! Every fixture reads, writes and reads back to the same joint world positions.

use flexmogen::io::bvh;
use flexmogen::motion::Motion;
use std::path::{Path, PathBuf};

fn fixtures() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut out = Vec::new();
    for dir in ["bandai", "cmu"] {
        for e in std::fs::read_dir(root.join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "bvh") {
                out.push(p);
            }
        }
    }
    out.sort();
    assert!(out.len() >= 9, "fixtures missing");
    out
}

/// Largest distance between matching joints (by name) of two clips over all frames, in cm.
fn max_world_error(a: &Motion, b: &Motion) -> f32 {
    assert_eq!(a.num_frames(), b.num_frames());
    let (pa, pb) = (a.world_positions(), b.world_positions());
    let (na, nb) = (a.num_joints(), b.num_joints());
    let map: Vec<usize> = a
        .skeleton
        .names()
        .map(|n| b.skeleton.index_of(n).expect("joint kept"))
        .collect();
    let mut worst = 0f32;
    for f in 0..a.num_frames() {
        for (j, &k) in map.iter().enumerate() {
            worst = worst.max(pa[f * na + j].distance(pb[f * nb + k]));
        }
    }
    worst
}

#[test]
fn fixtures_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let mut worst_all = 0f32;
    for path in fixtures() {
        let a = bvh::read_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let out = dir.path().join(path.file_name().unwrap());
        bvh::write_file(&out, &a.motion, &a.channels).unwrap();
        let b = bvh::read_file(&out).unwrap_or_else(|e| panic!("{e}"));

        let names_a: Vec<&str> = a.motion.skeleton.names().collect();
        let names_b: Vec<&str> = b.motion.skeleton.names().collect();
        assert_eq!(names_a, names_b, "{}", path.display());
        let parents_a: Vec<_> = a.motion.skeleton.joints.iter().map(|j| j.parent).collect();
        let parents_b: Vec<_> = b.motion.skeleton.joints.iter().map(|j| j.parent).collect();
        assert_eq!(parents_a, parents_b);
        assert_eq!(a.motion.num_frames(), b.motion.num_frames());
        assert_eq!(a.motion.fps, b.motion.fps, "{}", path.display());
        for (ca, cb) in a.channels.iter().zip(&b.channels) {
            assert_eq!(ca.order, cb.order, "rotation order kept");
        }
        assert!(b.channels[0].has_position, "root written with 6 channels");
        let err = max_world_error(&a.motion, &b.motion);
        assert!(
            err < 1e-3,
            "{}: world positions moved by {err} cm",
            path.display()
        );
        worst_all = worst_all.max(err);

        // bvh_anim reads the written text on its own too.
        let text = std::fs::read_to_string(&out).unwrap();
        let raw = bvh_anim::from_str(&text).unwrap();
        assert_eq!(raw.num_frames(), a.motion.num_frames());
        assert_eq!(raw.joints().count(), a.motion.num_joints());
    }
    eprintln!("largest round-trip world-position error: {worst_all:e} cm");
}

#[test]
fn fixture_shapes() {
    for path in fixtures() {
        let clip = bvh::read_file(&path).unwrap();
        let m = &clip.motion;
        if path.to_string_lossy().contains("cmu") {
            assert_eq!(m.num_joints(), 31);
            assert_eq!(m.fps, 120.0);
            assert!(clip.channels[0].has_position);
            assert!(clip.channels[1..].iter().all(|c| !c.has_position));
        } else {
            assert!(clip.channels.iter().all(|c| c.has_position));
            assert!(m.fps > 0.0);
        }
        assert!(m.num_frames() > 10);
    }
}

#[test]
fn written_file_is_atomic_and_replaces() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("clip.bvh");
    let a = bvh::read_file(&fixtures()[0]).unwrap();
    let short = a.motion.slice(0, 3);
    bvh::write_file(&out, &short, &a.channels).unwrap();
    bvh::write_file(&out, &a.motion.slice(0, 5), &a.channels).unwrap();
    let b = bvh::read_file(&out).unwrap();
    assert_eq!(b.motion.num_frames(), 5);
    // Only the target is left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn unwritable_clips_are_errors() {
    let a = bvh::read_file(&fixtures()[0]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bad.bvh");
    let mut m = a.motion.slice(0, 2);
    m.rotations[3].x = f32::NAN;
    let e = bvh::write_file(&out, &m, &a.channels)
        .unwrap_err()
        .to_string();
    assert!(e.contains("non-finite rotation"), "{e}");
    let e = bvh::write_file(&out, &a.motion, &a.channels[1..])
        .unwrap_err()
        .to_string();
    assert!(e.contains("channel layouts"), "{e}");
    assert!(!out.exists());
}

#[test]
fn written_files_get_ordinary_permissions() {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bvh");
        flexmogen::io::write_atomic(&path, b"x").unwrap();
        assert_eq!(
            std::fs::metadata(&path).unwrap().permissions().mode() & 0o777,
            0o644
        );
    }
}
