//! CMU subject 131 (31 joints, 120 fps, units of 1/0.45 inch) onto the model skeleton.
//!
//! Conventions measured here: the source floor (y = 0) stays at y = 0 after scaling, so the toe
//! joints of a foot on the ground sit a few centimetres up (dataset 2's own toe joints rest at
//! 4.25 cm). The pelvis follows the source's hip-joint midpoint, not its root joint (the CMU root sits
//! 9 cm above its hip joints once scaled, the model's 2 cm), so that is the trajectory compared.

use flexmogen::io::{bvh, retarget};
use flexmogen::motion::{rig, Motion};
use glam::Vec3;
use std::path::{Path, PathBuf};

const CLIPS: [&str; 3] = ["131_01", "131_02", "131_03"];

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("tests/fixtures/cmu/{name}.bvh"))
}

struct Case {
    src: Motion,
    out: retarget::Retargeted,
}

fn load(name: &str) -> Case {
    let p = path(name);
    let src = bvh::read_file(&p).unwrap().motion;
    let out = retarget::retarget(Path::new(&p), &src).unwrap();
    Case { src, out }
}

/// Source world positions of joint `name` at time `t` seconds, linearly interpolated.
fn source_at(src: &Motion, ws: &[Vec3], name: &str, t: f64) -> Vec3 {
    let j = src.skeleton.index_of(name).unwrap();
    let n = src.num_joints();
    let s = (t * src.fps as f64).min((src.num_frames() - 1) as f64);
    let i = s.floor() as usize;
    let a = (s - i as f64) as f32;
    let i1 = (i + 1).min(src.num_frames() - 1);
    ws[i * n + j].lerp(ws[i1 * n + j], a)
}

#[test]
fn cmu_clips_convert_to_30fps_on_the_rig() {
    for name in CLIPS {
        let c = load(name);
        let m = &c.out.motion;
        assert_eq!(m.skeleton, rig::skeleton());
        assert_eq!(m.fps, 30.0);
        let expected = c.src.duration_seconds() * 30.0;
        println!(
            "{name}: {} frames at 30 fps from {} at {} fps (duration × 30 = {expected:.2}), scale {:.4}",
            m.num_frames(),
            c.src.num_frames(),
            c.src.fps,
            c.out.report.scale
        );
        assert!((m.num_frames() as f32 - expected).abs() <= 1.0);
        assert!(c.out.report.filled.is_empty());
        // CMU units: 1/0.45 inch = 5.644 cm; the leg-length scale finds it within 0.2 %.
        assert!((c.out.report.scale - 2.54 / 0.45).abs() < 0.01 * 5.644);
        assert!(m
            .rotations
            .iter()
            .all(|q| q.is_finite() && q.is_normalized()));
    }
}

#[test]
fn cmu_hip_trajectory_matches_scaled_source() {
    for name in CLIPS {
        let c = load(name);
        let m = &c.out.motion;
        let scale = c.out.report.scale;
        let ws = c.src.world_positions();
        let wt = m.world_positions();
        let n = rig::NUM_JOINTS;
        let (mut worst_mid, mut worst_root) = (0f32, 0f32);
        for f in 0..m.num_frames() {
            let t = f as f64 / 30.0;
            let mid_s = 0.5
                * (source_at(&c.src, &ws, "LeftHip", t) + source_at(&c.src, &ws, "RightHip", t))
                * scale;
            let mid_t = 0.5 * (wt[f * n + rig::UPPER_LEG_L] + wt[f * n + rig::UPPER_LEG_R]);
            worst_mid = worst_mid.max((mid_s - mid_t).length());
            let root_s = source_at(&c.src, &ws, "Hips", t) * scale;
            worst_root = worst_root.max((root_s - wt[f * n]).length());
        }
        println!(
            "{name}: max hip-joint-midpoint error {worst_mid:.4} cm; root joint offset from scaled CMU root up to {worst_root:.2} cm (rig difference)"
        );
        assert!(worst_mid < 2.0, "{name}: {worst_mid}");
    }
}

/// 5th percentile: the height a joint has when its part of the foot is on the floor.
fn ground_of(heights: impl Iterator<Item = f32>) -> f32 {
    let mut v: Vec<f32> = heights.collect();
    v.sort_by(f32::total_cmp);
    v[v.len() / 20]
}

/// Stance: the ankle and toe joints both move less than 1 cm in a frame (30 fps) in the converted
/// clip. Contact height: the lower of ankle and toe above their own ground heights (heel or ball on
/// the floor), measured on the converted clip and, with its own grounds, on the scaled source. In
/// these clips the performer also stands still on tiptoe, where CMU's toe joint rises ~3–5 cm above
/// its flat-foot height in the source itself: those frames are held to following the source, and
/// the 3 cm ground bound applies where the source foot is planted.
#[test]
fn cmu_feet_stay_on_the_ground_in_stance() {
    for name in CLIPS {
        let c = load(name);
        let m = &c.out.motion;
        let scale = c.out.report.scale;
        let wt = m.world_positions();
        let ws = c.src.world_positions();
        let (n, ns) = (rig::NUM_JOINTS, c.src.num_joints());
        let (frames, sframes) = (m.num_frames(), c.src.num_frames());
        let (mut worst_all, mut worst_planted, mut worst_vs_source) = (0f32, 0f32, 0f32);
        let (mut stance, mut planted) = (0, 0);
        let mut grounds = Vec::new();
        for (foot, toe, sfoot, stoe) in [
            (rig::FOOT_L, rig::TOES_L, "LeftAnkle", "LeftToe"),
            (rig::FOOT_R, rig::TOES_R, "RightAnkle", "RightToe"),
        ] {
            let (sf, st) = (
                c.src.skeleton.index_of(sfoot).unwrap(),
                c.src.skeleton.index_of(stoe).unwrap(),
            );
            let foot_ground = ground_of((0..frames).map(|f| wt[f * n + foot].y));
            let toe_ground = ground_of((0..frames).map(|f| wt[f * n + toe].y));
            let sfoot_ground = ground_of((0..sframes).map(|f| ws[f * ns + sf].y * scale));
            let stoe_ground = ground_of((0..sframes).map(|f| ws[f * ns + st].y * scale));
            grounds.push(toe_ground);
            for f in 1..frames {
                let still = |j: usize| (wt[f * n + j] - wt[(f - 1) * n + j]).length() < 1.0;
                if !(still(foot) && still(toe)) {
                    continue;
                }
                stance += 1;
                let h = (wt[f * n + foot].y - foot_ground).min(wt[f * n + toe].y - toe_ground);
                let s = f * 4; // the same instant at 120 fps
                let hs = (ws[s * ns + sf].y * scale - sfoot_ground)
                    .min(ws[s * ns + st].y * scale - stoe_ground);
                worst_all = worst_all.max(h.abs());
                worst_vs_source = worst_vs_source.max((h - hs).abs());
                if hs.abs() < 1.5 {
                    planted += 1;
                    worst_planted = worst_planted.max(h.abs());
                }
            }
        }
        println!(
            "{name}: toe ground L/R {:.2}/{:.2} cm (dataset 2: 4.25); {stance} stance foot-frames: max contact height {worst_all:.2} cm, max difference to the scaled source {worst_vs_source:.2} cm; {planted} with the source foot planted: max contact height {worst_planted:.2} cm",
            grounds[0], grounds[1]
        );
        assert!(planted > 20, "{name}: no stance found");
        assert!(worst_planted < 3.0, "{name}: {worst_planted}");
        assert!(worst_vs_source < 2.0, "{name}: {worst_vs_source}");
        for g in grounds {
            assert!((g - 4.25).abs() < 3.0, "{name}: toe ground {g}");
        }
    }
}

#[test]
fn cmu_bone_directions_match_source() {
    let bones = [
        ("UpperArm_L", "LowerArm_L", "LeftShoulder", "LeftElbow"),
        ("UpperArm_R", "LowerArm_R", "RightShoulder", "RightElbow"),
        ("LowerArm_L", "Hand_L", "LeftElbow", "LeftWrist"),
        ("UpperLeg_L", "LowerLeg_L", "LeftHip", "LeftKnee"),
        ("UpperLeg_R", "LowerLeg_R", "RightHip", "RightKnee"),
        ("LowerLeg_R", "Foot_R", "RightKnee", "RightAnkle"),
        ("Foot_L", "Toes_L", "LeftAnkle", "LeftToe"),
    ];
    for name in CLIPS {
        let c = load(name);
        let m = &c.out.motion;
        let ws = c.src.world_positions();
        let wt = m.world_positions();
        let (ns, n) = (c.src.num_joints(), rig::NUM_JOINTS);
        let mut worst = 0f32;
        let frames = m.num_frames();
        for f in [0, frames / 4, frames / 2, 3 * frames / 4, frames - 1] {
            let sf = f * 4; // 120 fps → 30 fps: every 4th source frame, no interpolation
            for (ta, tb, sa, sb) in bones {
                let t = |j: &str| wt[f * n + rig::index_of(j).unwrap()];
                let s = |j: &str| ws[sf * ns + c.src.skeleton.index_of(j).unwrap()];
                let dt = (t(tb) - t(ta)).normalize();
                let ds = (s(sb) - s(sa)).normalize();
                worst = worst.max(dt.dot(ds).clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
        println!(
            "{name}: max bone direction error {worst:.4}° (arms, forearm, thighs, shin, foot)"
        );
        assert!(worst < 3.0, "{name}: {worst}°");
    }
}

/// 131_01 with its lower back turned `degrees` about `axis_of(forward)` on every frame (a stoop
/// forward, or a lean to the side), and the whole clip moved `drop` source units down.
fn bent(name: &str, degrees: f32, sideways: bool, drop: f32) -> Motion {
    let mut m = load(name).src;
    let back = m.skeleton.index_of("lowerback").unwrap();
    // Forward is where the toes point from the ankles in the rest pose.
    let ws = m.world_positions();
    let (toe, ankle) = (
        m.skeleton.index_of("LeftToe").unwrap(),
        m.skeleton.index_of("LeftAnkle").unwrap(),
    );
    let fwd = (ws[toe] - ws[ankle]).with_y(0.0).normalize();
    let axis = if sideways {
        fwd
    } else {
        Vec3::Y.cross(fwd).normalize()
    };
    for f in 0..m.num_frames() {
        let r = &mut m.rotations_mut(f)[back];
        *r = glam::Quat::from_axis_angle(axis, degrees.to_radians()) * *r;
        m.translations_mut(f)[0].y -= drop;
    }
    m
}

/// The floor a converted clip stands on (0 is right), and its lowest foot joint.
fn floor_and_lowest(m: &Motion) -> (f32, f32) {
    (
        retarget::floor_height(m).unwrap(),
        flexmogen::motion::foot_lock::lowest_foot(m),
    )
}

#[test]
fn stooped_and_leaning_references_convert_with_the_feet_on_the_floor() {
    // The lower back bent 40–60° forward (the head then nearer the horizontal than the vertical
    // from the hips, as in a deep stoop) or 40° to the side; the legs still stand.
    let plain = load("131_01").out;
    let (floor0, low0) = floor_and_lowest(&plain.motion);
    for (degrees, sideways) in [(40.0, false), (50.0, false), (60.0, false), (40.0, true)] {
        let src = bent("131_01", degrees, sideways, 0.0);
        let out = retarget::retarget(Path::new("bent.bvh"), &src).unwrap();
        let (floor, low) = floor_and_lowest(&out.motion);
        println!(
            "{degrees}° {}: up {} from the {}, floor {floor:+.2} cm, lowest foot {low:.2} cm \
             (upright: {floor0:+.2}, {low0:.2})",
            if sideways { "sideways" } else { "forward" },
            out.report.up_axis,
            out.report.up_axis_from
        );
        assert_eq!(out.report.up_axis, "+Y");
        // CMU's toe joint stands ~3 cm higher than the model's: within the tolerance, not moved.
        assert!(
            (floor - floor0).abs() < 1.0,
            "{degrees}°: floor at {floor} cm vs {floor0}"
        );
        assert!(
            floor.abs() < retarget::FLOOR_TOLERANCE,
            "{degrees}°: floor at {floor} cm"
        );
        assert!(
            (low - low0).abs() < 2.0,
            "{degrees}°: lowest foot {low} vs {low0}"
        );
    }
}

#[test]
fn a_reference_recorded_below_the_floor_is_put_on_it() {
    // A capture whose floor lies 71 cm under y = 0 (scaled), stooped as well.
    let scale = load("131_01").out.report.scale;
    let src = bent("131_01", 50.0, false, 71.0 / scale);
    let out = retarget::retarget(Path::new("low.bvh"), &src).unwrap();
    let (floor, low) = floor_and_lowest(&out.motion);
    println!(
        "floor moved {:+.2} cm; floor {floor:+.2}, lowest foot {low:.2}",
        out.report.floor_shift
    );
    // 71 cm less the CMU toe joint's ~3 cm above the model's.
    assert!(
        (out.report.floor_shift - 71.0).abs() < retarget::FLOOR_TOLERANCE,
        "{}",
        out.report.floor_shift
    );
    assert!(
        floor.abs() < 1.0 && low > -1.0,
        "floor {floor}, lowest foot {low}"
    );
}

#[test]
fn a_z_up_stooped_reference_is_turned_by_its_floor_contacts() {
    // The rest pose (offsets) stands along +Y while the animation stands along +Z: the feet are
    // lowest along +Z, so the contacts overrule the offsets.
    let src = bent("131_01", 50.0, false, 0.0);
    let r = glam::Quat::from_rotation_x(std::f32::consts::FRAC_PI_2); // +Y → +Z
    let mut z = src.clone();
    for f in 0..z.num_frames() {
        let root = &mut z.rotations_mut(f)[0];
        *root = r * *root;
        let t = &mut z.translations_mut(f)[0];
        *t = r * *t;
    }
    let out = retarget::retarget(Path::new("z.bvh"), &z).unwrap();
    assert_eq!(out.report.up_axis, "+Z");
    assert!(
        out.report.up_axis_from.contains("contacts"),
        "{}",
        out.report.up_axis_from
    );
    let (floor, _) = floor_and_lowest(&out.motion);
    let (floor0, _) = floor_and_lowest(&load("131_01").out.motion);
    assert!(
        (floor - floor0).abs() < 1.0,
        "floor at {floor} cm vs {floor0}"
    );
}

#[test]
fn every_clip_we_write_converts_again() {
    // What `convert` writes (the model skeleton, whose zero pose is a straight line) is read back
    // and converted again: the same up axis from its rest pose, the same floor, the same motion.
    let dir = std::env::temp_dir().join(format!("reconvert-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (i, src) in [
        load("131_02").src,
        bent("131_01", 60.0, false, 0.0),
        bent("131_03", 40.0, true, 0.0),
    ]
    .iter()
    .enumerate()
    {
        let once = retarget::retarget(Path::new("a.bvh"), src).unwrap().motion;
        let p = dir.join(format!("{i}.bvh"));
        bvh::write_file(&p, &once, &bvh::default_layout(&once.skeleton)).unwrap();
        let read = bvh::read_file(&p).unwrap().motion;
        let again = retarget::retarget(&p, &read).unwrap();
        assert_eq!(again.report.up_axis, "+Y", "clip {i}");
        assert_eq!(again.report.floor_shift, 0.0, "clip {i}");
        let (wa, wb) = (once.world_positions(), again.motion.world_positions());
        let worst = wa
            .iter()
            .zip(&wb)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, f32::max);
        assert!(
            worst < 0.5,
            "clip {i}: a joint moved {worst} cm on the second conversion"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
