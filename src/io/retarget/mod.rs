//! Retargeting: bring any humanoid BVH onto the model skeleton (21 joints, 30 fps, centimetres, Y up).
//!
//! Three steps, each kept separate so `inspect` can show what happened:
//!
//! 1. **Mapping** ([`map_skeleton`]): every source joint name is normalized (namespace prefix such as
//!    `mixamorig:` or `Bip01 ` dropped, lowercased, separators removed, a left/right marker split off)
//!    and looked up in an alias table. Chains with several candidates are then resolved by structure:
//!    `Chest` is the joint where the two arms branch off, `Spine` the first joint above the hips on the
//!    way there, `Neck` the last joint before the head. Joints on the way between two mapped joints are
//!    *skipped*: their rotations reach the mapped child through its world rotation.
//! 2. **Rest alignment**: the model's own zero pose is a degenerate straight line (every bone along
//!    ±X, the left leg pointing up through the torso), so it cannot be matched to anything. We align
//!    to the model's *reference T-pose* instead ([`reference_frames`]), whose per-bone axes follow the
//!    data's conventions (measured on dataset 2: e.g. the knee hinges about the thigh's local Y, which
//!    points to the body's left). The source's reference pose is its zero pose (CMU, Mixamo: a T- or
//!    A-pose), except for sources that use the model skeleton's own joints (Bandai files), whose zero
//!    pose is the same straight line: those take the model's reference pose, so the mapping is exactly
//!    the identity. Per joint, the target reference frame is carried into the source's body frame
//!    (left from the hip joints, up from hips to chest) and then swung by the *minimal* rotation that
//!    puts its bone onto the source bone. That fixes twist: the twist reference is the body's
//!    left/up/forward frame of both reference poses, which is well defined as long as each source bone
//!    is within 120° of the T-pose direction (arms down or sideways, legs down).
//! 3. **Per frame**: target world rotation `G_t[j] = G_s[src(j)] · C[j]` with the fixed
//!    `C[j] = R_s[src(j)]⁻¹ · P[j]` (source reference frame to aligned target frame), so every mapped
//!    bone keeps its world-space direction; filled joints keep their reference relation to the parent.
//!    The pelvis is placed so that the midpoint of the two hip joints follows the source's hip-joint
//!    midpoint times the leg-length scale (the root joint itself sits at rig-specific heights above
//!    the hips: CMU's is 9 cm above its hip joints once scaled, the model's 2 cm). The clip is first
//!    resampled to 30 fps.

use super::IoError;
use crate::motion::fk::{world_pose, WorldPose};
use crate::motion::rig;
use crate::motion::{Motion, Skeleton};
use glam::{Mat3, Quat, Vec3};
use serde::Serialize;
use std::path::Path;

/// Frame rate of everything retargeted onto the model skeleton.
const TARGET_FPS: f32 = crate::motion::FPS as f32;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

/// What a joint name says it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Hips,
    SpineLike,
    Neck,
    Head,
    Clavicle,
    /// "Shoulder" is the clavicle in Mixamo/MotionBuilder rigs but the upper arm in CMU's: resolved
    /// per side by whether an `Arm`/`UpperArm` joint exists too.
    ShoulderWord,
    UpperArm,
    LowerArm,
    Hand,
    UpperLeg,
    LowerLeg,
    Foot,
    Toes,
}

/// A classified joint name; `priority` 0 is the preferred alias when several joints match one role
/// (e.g. `Hand` over `Wrist`, `Foot` over `Ankle`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NameClass {
    pub kind: Kind,
    pub side: Option<Side>,
    pub priority: u8,
}

/// Aliases without a side, after normalization and with trailing digits stripped.
const UNSIDED: &[(&str, Kind, u8)] = &[
    ("hips", Kind::Hips, 0),
    ("pelvis", Kind::Hips, 0),
    ("hip", Kind::Hips, 1),
    ("spine", Kind::SpineLike, 0),
    ("chest", Kind::SpineLike, 0),
    ("upperchest", Kind::SpineLike, 0),
    ("lowerback", Kind::SpineLike, 0),
    ("upperback", Kind::SpineLike, 0),
    ("back", Kind::SpineLike, 1),
    ("torso", Kind::SpineLike, 1),
    ("abdomen", Kind::SpineLike, 1),
    ("waist", Kind::SpineLike, 1),
    ("thorax", Kind::SpineLike, 1),
    ("neck", Kind::Neck, 0),
    ("lowerneck", Kind::Neck, 1),
    ("upperneck", Kind::Neck, 1),
    ("head", Kind::Head, 0),
];

/// Aliases that need a side marker (`Left…`, `L_…`, `…_l`, `….L`, CMU's `lhand`).
const SIDED: &[(&str, Kind, u8)] = &[
    ("clavicle", Kind::Clavicle, 0),
    ("collar", Kind::Clavicle, 0),
    ("collarbone", Kind::Clavicle, 0),
    ("shoulder", Kind::ShoulderWord, 0),
    ("arm", Kind::UpperArm, 0),
    ("upperarm", Kind::UpperArm, 0),
    ("uparm", Kind::UpperArm, 0),
    ("humerus", Kind::UpperArm, 0),
    ("forearm", Kind::LowerArm, 0),
    ("lowerarm", Kind::LowerArm, 0),
    ("lowarm", Kind::LowerArm, 0),
    ("elbow", Kind::LowerArm, 1),
    ("hand", Kind::Hand, 0),
    ("wrist", Kind::Hand, 1),
    ("upleg", Kind::UpperLeg, 0),
    ("upperleg", Kind::UpperLeg, 0),
    ("thigh", Kind::UpperLeg, 0),
    ("femur", Kind::UpperLeg, 0),
    ("hip", Kind::UpperLeg, 1),
    ("leg", Kind::LowerLeg, 0),
    ("lowerleg", Kind::LowerLeg, 0),
    ("lowleg", Kind::LowerLeg, 0),
    ("calf", Kind::LowerLeg, 0),
    ("shin", Kind::LowerLeg, 0),
    ("knee", Kind::LowerLeg, 1),
    ("foot", Kind::Foot, 0),
    ("ankle", Kind::Foot, 1),
    ("toe", Kind::Toes, 0),
    ("toes", Kind::Toes, 0),
    ("toebase", Kind::Toes, 0),
    ("ball", Kind::Toes, 1),
];

/// Lowercase alphanumeric words of a name after its namespace (`mixamorig:`, `Armature|`).
pub fn name_tokens(name: &str) -> Vec<String> {
    let base = name.rsplit([':', '|']).next().unwrap_or(name);
    base.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|t| !t.is_empty())
        .map(|t| t.to_ascii_lowercase())
        .collect()
}

/// The name as matched: namespace dropped, lowercase, separators removed (`mixamorig:Left_Up-Leg`
/// → `leftupleg`).
pub fn normalize_name(name: &str) -> String {
    name_tokens(name).concat()
}

fn lookup(table: &[(&str, Kind, u8)], s: &str) -> Option<(Kind, u8)> {
    let find = |s: &str| table.iter().find(|e| e.0 == s).map(|e| (e.1, e.2));
    find(s).or_else(|| {
        let stripped = s.trim_end_matches(|c: char| c.is_ascii_digit());
        (!stripped.is_empty() && stripped.len() < s.len())
            .then(|| find(stripped))
            .flatten()
    })
}

fn classify_joined(s: &str) -> Option<NameClass> {
    if s.is_empty() {
        return None;
    }
    if let Some((kind, priority)) = lookup(UNSIDED, s) {
        return Some(NameClass {
            kind,
            side: None,
            priority,
        });
    }
    let mut splits: Vec<(Side, &str)> = Vec::new();
    for (word, side) in [("left", Side::Left), ("right", Side::Right)] {
        if let Some(rest) = s.strip_prefix(word) {
            splits.push((side, rest));
        }
        if let Some(rest) = s.strip_suffix(word) {
            splits.push((side, rest));
        }
    }
    // Single-letter markers (`lhand`, `uplegl`) only count when the rest is a known alias, so
    // `lowerback` never becomes a left "owerback".
    for (letter, side) in [("l", Side::Left), ("r", Side::Right)] {
        if let Some(rest) = s.strip_prefix(letter) {
            splits.push((side, rest));
        }
        if let Some(rest) = s.strip_suffix(letter) {
            splits.push((side, rest));
        }
    }
    splits.into_iter().find_map(|(side, rest)| {
        lookup(SIDED, rest).map(|(kind, priority)| NameClass {
            kind,
            side: Some(side),
            priority,
        })
    })
}

/// Classify a joint name. Leading words are dropped one at a time when the whole name is not an
/// alias, which handles rig prefixes such as `Bip01 L Thigh` or `Character1_LeftUpLeg`.
pub fn classify_name(name: &str) -> Option<NameClass> {
    let toks = name_tokens(name);
    (0..toks.len()).find_map(|start| classify_joined(&toks[start..].concat()))
}

/// Source joint (or none) for every model joint, plus what the mapping did with the rest.
#[derive(Clone, Debug, PartialEq)]
pub struct SkeletonMapping {
    /// Per model joint, the source joint index; `None` = filled.
    pub source: [Option<usize>; rig::NUM_JOINTS],
    /// Source joints between two mapped joints; their rotation is folded into the mapped child.
    pub skipped: Vec<usize>,
    /// Source joints above the hips (static transforms such as Bandai's `joint_Root`).
    pub above_root: Vec<usize>,
    /// True when the source uses the model skeleton's own joints (names and parents), so its zero
    /// pose is the model's degenerate line and the model's reference pose is used for it too.
    pub model_convention: bool,
}

const ESSENTIAL: [usize; 14] = [0, 2, 6, 7, 8, 10, 11, 12, 13, 14, 15, 17, 18, 19];

fn describe(j: usize) -> &'static str {
    match j {
        0 => "hips",
        1 => "lower spine",
        2 => "spine/chest (the joint the arms branch from)",
        3 => "neck",
        4 => "head",
        5 => "left clavicle",
        6 => "left upper arm",
        7 => "left forearm",
        8 => "left hand",
        9 => "right clavicle",
        10 => "right upper arm",
        11 => "right forearm",
        12 => "right hand",
        13 => "left thigh",
        14 => "left shin",
        15 => "left foot",
        16 => "left toes",
        17 => "right thigh",
        18 => "right shin",
        19 => "right foot",
        _ => "right toes",
    }
}

fn is_ancestor(sk: &Skeleton, a: usize, mut b: usize) -> bool {
    while let Some(p) = sk.joints[b].parent {
        if p == a {
            return true;
        }
        b = p;
    }
    false
}

/// Joints strictly between ancestor `a` and descendant `b`, top-down.
fn between(sk: &Skeleton, a: usize, b: usize) -> Vec<usize> {
    let mut out = Vec::new();
    let mut cur = sk.joints[b].parent;
    while let Some(p) = cur {
        if p == a {
            break;
        }
        out.push(p);
        cur = sk.joints[p].parent;
    }
    out.reverse();
    out
}

fn ancestors_inclusive(sk: &Skeleton, mut j: usize) -> Vec<usize> {
    let mut out = vec![j];
    while let Some(p) = sk.joints[j].parent {
        out.push(p);
        j = p;
    }
    out
}

fn lca(sk: &Skeleton, a: usize, b: usize) -> usize {
    let aa = ancestors_inclusive(sk, a);
    ancestors_inclusive(sk, b)
        .into_iter()
        .find(|x| aa.contains(x))
        .unwrap_or(0)
}

/// Map a source skeleton onto the model joints. Errors list every essential joint that is missing
/// (hips, spine, both legs down to the foot, both arms down to the hand) or sits in the wrong place.
pub fn map_skeleton(path: &Path, sk: &Skeleton) -> Result<SkeletonMapping, IoError> {
    let n = sk.len();
    let classes: Vec<Option<NameClass>> =
        sk.joints.iter().map(|j| classify_name(&j.name)).collect();
    let depth: Vec<usize> = (0..n)
        .map(|j| ancestors_inclusive(sk, j).len() - 1)
        .collect();
    // Best joint of the given kinds (in order of preference), side, optionally under a joint.
    let best = |kinds: &[Kind], side: Option<Side>, under: Option<usize>| -> Option<usize> {
        for &kind in kinds {
            let found = (0..n)
                .filter(|&j| {
                    classes[j].is_some_and(|c| c.kind == kind && c.side == side)
                        && under.is_none_or(|u| is_ancestor(sk, u, j))
                })
                .min_by_key(|&j| (classes[j].map(|c| c.priority), depth[j]));
            if found.is_some() {
                return found;
            }
        }
        None
    };
    let mut src: [Option<usize>; rig::NUM_JOINTS] = [None; rig::NUM_JOINTS];
    let mut problems: Vec<String> = Vec::new();
    let hips = best(&[Kind::Hips], None, None);
    src[rig::HIPS] = hips;
    let sides = [(Side::Left, 5usize, 13usize), (Side::Right, 9, 17)];
    for (side, arm0, leg0) in sides {
        let s = Some(side);
        let has_upper_arm = best(&[Kind::UpperArm], s, hips).is_some();
        let (upper_kinds, clav_kinds): (&[Kind], &[Kind]) = if has_upper_arm {
            (&[Kind::UpperArm], &[Kind::Clavicle, Kind::ShoulderWord])
        } else {
            (&[Kind::ShoulderWord], &[Kind::Clavicle])
        };
        src[arm0 + 1] = best(upper_kinds, s, hips);
        src[arm0 + 2] = best(&[Kind::LowerArm], s, src[arm0 + 1].or(hips));
        src[arm0 + 3] = best(&[Kind::Hand], s, src[arm0 + 2].or(hips));
        src[arm0] = src[arm0 + 1]
            .and_then(|ua| best(clav_kinds, s, hips).filter(|&c| is_ancestor(sk, c, ua)));
        src[leg0] = best(&[Kind::UpperLeg], s, hips);
        src[leg0 + 1] = best(&[Kind::LowerLeg], s, src[leg0].or(hips));
        src[leg0 + 2] = best(&[Kind::Foot], s, src[leg0 + 1].or(hips));
        src[leg0 + 3] = src[leg0 + 2].and_then(|f| best(&[Kind::Toes], s, Some(f)));
    }
    // Chains must hang in the right order (a forearm below its upper arm and so on).
    let chains: [&[usize]; 4] = [
        &[6, 7, 8],
        &[10, 11, 12],
        &[0, 13, 14, 15],
        &[0, 17, 18, 19],
    ];
    for chain in chains {
        for w in chain.windows(2) {
            if let (Some(a), Some(b)) = (src[w[0]], src[w[1]]) {
                if !is_ancestor(sk, a, b) {
                    problems.push(format!(
                        "{} ({}) is not below {} ({})",
                        sk.joints[b].name,
                        rig::skeleton().joints[w[1]].name,
                        sk.joints[a].name,
                        rig::skeleton().joints[w[0]].name
                    ));
                }
            }
        }
    }
    let mut skipped = Vec::new();
    // Spine: structural, from where the two arms branch.
    let arm_root = |a: usize| src[a].or(src[a + 1]);
    if let (Some(h), Some(l), Some(r)) = (hips, arm_root(5), arm_root(9)) {
        let branch = lca(sk, l, r);
        if branch != h && is_ancestor(sk, h, branch) {
            src[rig::HIPS + 2] = Some(branch);
            let path = between(sk, h, branch);
            if let Some(&first) = path.first() {
                src[1] = Some(first);
            }
            // Head and neck above the branch.
            src[rig::HEAD] = best(&[Kind::Head], None, Some(branch));
            if let Some(head) = src[rig::HEAD] {
                src[3] = between(sk, branch, head).last().copied();
            } else {
                src[3] = best(&[Kind::Neck], None, Some(branch));
            }
        } else {
            problems.push(format!(
                "the arms ({}, {}) do not branch from a joint above the hips ({})",
                sk.joints[l].name, sk.joints[r].name, sk.joints[h].name
            ));
        }
    } else if hips.is_some_and(|h| best(&[Kind::SpineLike], None, Some(h)).is_some()) {
        // Arms are missing (reported below); do not also report the spine, which exists by name.
        src[2] = hips.and_then(|h| best(&[Kind::SpineLike], None, Some(h)));
    }
    let missing: Vec<String> = ESSENTIAL
        .iter()
        .filter(|&&j| src[j].is_none())
        .map(|&j| format!("{} ({})", rig::skeleton().joints[j].name, describe(j)))
        .collect();
    if !missing.is_empty() {
        problems.insert(0, format!("missing {}", missing.join(", ")));
    }
    if !problems.is_empty() {
        return Err(IoError::invalid(
            path,
            format!(
                "cannot map the skeleton onto the model skeleton: {}",
                problems.join("; ")
            ),
        ));
    }
    // Skipped = between a mapped joint and its nearest mapped model ancestor.
    let msk = rig::skeleton();
    for j in 1..rig::NUM_JOINTS {
        let Some(s) = src[j] else { continue };
        let mut p = msk.joints[j].parent;
        while let Some(pp) = p {
            if let Some(ps) = src[pp] {
                skipped.extend(between(sk, ps, s));
                break;
            }
            p = msk.joints[pp].parent;
        }
    }
    skipped.sort_unstable();
    skipped.dedup();
    let hips = src[rig::HIPS].unwrap_or(0);
    let mut above_root = ancestors_inclusive(sk, hips);
    above_root.remove(0);
    above_root.reverse();
    // Same names, same parents and the same bone directions as the model: then the zero pose is
    // the model's straight line, not a natural pose.
    let model_convention = (0..rig::NUM_JOINTS).all(|j| {
        src[j].is_some_and(|s| {
            sk.joints[s].name == msk.joints[j].name
                && (msk.joints[j].parent.is_none()
                    || sk.joints[s]
                        .offset
                        .normalize_or_zero()
                        .dot(msk.joints[j].offset.normalize())
                        > 0.99)
                && match (msk.joints[j].parent, sk.joints[s].parent) {
                    (Some(mp), Some(sp)) => sk.joints[sp].name == msk.joints[mp].name,
                    (None, _) => true,
                    _ => false,
                }
        })
    });
    Ok(SkeletonMapping {
        source: src,
        skipped,
        above_root,
        model_convention,
    })
}

/// The model's reference T-pose as world rotations, in a body frame with left = +X, up = +Y,
/// forward = +Z. Axes per bone follow dataset 2 (checked on its clips: in a standing frame the
/// spine's local Y points forward and Z left; a left limb's Y points up (arm) or left (leg), the
/// knee and elbow hinge about local Y; right-side bones point along −X and their frames are the
/// left ones turned half a turn about the left axis).
pub fn reference_frames() -> [Quat; rig::NUM_JOINTS] {
    let (l, u, f) = (Vec3::X, Vec3::Y, Vec3::Z);
    let fr = |x: Vec3, y: Vec3, z: Vec3| Quat::from_mat3(&Mat3::from_cols(x, y, z));
    let hips = fr(u, -l, f);
    let spine = fr(u, f, l);
    let arm_l = fr(l, u, f);
    let arm_r = fr(l, -u, -f);
    let leg_l = fr(-u, l, f);
    let foot_l = fr(f, l, u);
    let leg_r = fr(u, l, -f);
    let foot_r = fr(-f, l, -u);
    [
        hips, spine, spine, spine, spine, arm_l, arm_l, arm_l, arm_l, arm_r, arm_r, arm_r, arm_r,
        leg_l, leg_l, foot_l, foot_l, leg_r, leg_r, foot_r, foot_r,
    ]
}

/// Local rotations that pose the model skeleton in its reference T-pose.
pub fn reference_local_rotations() -> [Quat; rig::NUM_JOINTS] {
    let frames = reference_frames();
    let sk = rig::skeleton();
    let mut out = [Quat::IDENTITY; rig::NUM_JOINTS];
    for (j, joint) in sk.joints.iter().enumerate() {
        out[j] = match joint.parent {
            Some(p) => (frames[p].inverse() * frames[j]).normalize(),
            None => frames[j],
        };
    }
    out
}

/// What `inspect` shows about a retarget.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RetargetReport {
    /// One entry per model joint, in model order.
    pub mapping: Vec<MappedJoint>,
    /// Source joints that were not mapped (fingers, twist bones, skipped and above-root joints).
    pub unmapped: Vec<String>,
    /// Unmapped joints between two mapped ones: their rotation is folded into the mapped child.
    pub skipped: Vec<String>,
    /// Joints above the source hips; their (usually static) transform is applied to the hips.
    pub above_root: Vec<String>,
    /// Model joints with no source joint: they keep their reference-pose relation to the parent.
    pub filled: Vec<String>,
    /// Model leg length / source leg length (hip-to-ankle chain); source units → centimetres.
    pub scale: f32,
    pub source_leg_length: f32,
    pub model_leg_length: f32,
    /// The source axis that points up (`+Y`, `+Z`, …); rotated onto +Y.
    pub up_axis: String,
    /// Which pose of the source was aligned with the model's reference T-pose.
    pub reference: String,
    pub source_fps: f32,
    pub source_frames: usize,
    pub fps: f32,
    pub frames: usize,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct MappedJoint {
    pub model: String,
    /// `None` when filled.
    pub source: Option<String>,
}

/// A clip on the model skeleton plus the report of how it got there.
#[derive(Clone, Debug)]
pub struct Retargeted {
    pub motion: Motion,
    pub report: RetargetReport,
}

/// Resample to `fps` by time: slerp rotations, lerp translations. Output frame `k` is at `k / fps`
/// seconds; the last one is the last such instant inside the clip (a tolerance keeps an exactly
/// aligned last frame, e.g. 121 frames at 120 fps give 31 at 30 fps).
pub fn resample(m: &Motion, fps: f32) -> Motion {
    let n_in = m.num_frames();
    if n_in == 0 || (m.fps - fps).abs() < 1e-6 {
        let mut out = m.clone();
        out.fps = fps;
        return out;
    }
    let ratio = m.fps as f64 / fps as f64;
    let span = (n_in - 1) as f64 / ratio;
    let n_out = (span + 1e-4).floor() as usize + 1;
    let nj = m.num_joints();
    let mut rotations = Vec::with_capacity(n_out * nj);
    let mut translations = Vec::with_capacity(n_out * nj);
    for k in 0..n_out {
        let s = (k as f64 * ratio).min((n_in - 1) as f64);
        let mut i = s.floor() as usize;
        let mut a = (s - i as f64) as f32;
        if i >= n_in - 1 {
            i = n_in - 1;
            a = 0.0;
        }
        if a < 1e-6 {
            rotations.extend_from_slice(m.rotations(i));
            translations.extend_from_slice(m.translations(i));
            continue;
        }
        let (r0, r1) = (m.rotations(i), m.rotations(i + 1));
        let (t0, t1) = (m.translations(i), m.translations(i + 1));
        for j in 0..nj {
            rotations.push(r0[j].slerp(r1[j], a).normalize());
            translations.push(t0[j].lerp(t1[j], a));
        }
    }
    Motion {
        skeleton: m.skeleton.clone(),
        fps,
        rotations,
        translations,
    }
}

/// Body frame (columns left, up, forward) from reference-pose world positions of the hips, chest
/// and the two thighs (falling back to the upper arms when the hip joints coincide).
fn body_frame(p: &[Vec3], hips: usize, chest: usize, lr: [(usize, usize); 2]) -> Option<Quat> {
    let up = (p[chest] - p[hips]).try_normalize()?;
    let left = lr.iter().find_map(|&(l, r)| {
        let v = p[l] - p[r];
        (v - up * v.dot(up)).try_normalize()
    })?;
    let fwd = left.cross(up);
    Some(Quat::from_mat3(&Mat3::from_cols(left, up, fwd)))
}

fn axis_name(v: Vec3) -> String {
    let a = v.abs();
    let (i, c) = if a.x >= a.y && a.x >= a.z {
        (0, v.x)
    } else if a.y >= a.z {
        (1, v.y)
    } else {
        (2, v.z)
    };
    format!("{}{}", if c >= 0.0 { "+" } else { "-" }, ["X", "Y", "Z"][i])
}

/// Model-chain child used for each model joint's bone direction (leaves use their end site).
const CHAIN_CHILD: [Option<usize>; rig::NUM_JOINTS] = [
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    None,
    Some(6),
    Some(7),
    Some(8),
    None,
    Some(10),
    Some(11),
    Some(12),
    None,
    Some(14),
    Some(15),
    Some(16),
    None,
    Some(18),
    Some(19),
    Some(20),
    None,
];

/// Direction from a source joint to its tip when no mapped child gives one: the mean of its nearest
/// descendants that are away from it (fingers of a hand), else its end site.
fn source_tip(sk: &Skeleton, pos: &[Vec3], rot: &[Quat], s: usize) -> Option<Vec3> {
    let mut level: Vec<usize> = sk.children(s).collect();
    while !level.is_empty() {
        let far: Vec<Vec3> = level
            .iter()
            .map(|&c| pos[c] - pos[s])
            .filter(|d| d.length() > 1e-5)
            .collect();
        if !far.is_empty() {
            return (far.iter().copied().sum::<Vec3>() / far.len() as f32).try_normalize();
        }
        level = level.iter().flat_map(|&c| sk.children(c)).collect();
    }
    sk.joints[s]
        .end_site
        .and_then(|e| (rot[s] * e).try_normalize())
}

/// Retarget a clip read from `path` (named in errors) onto the model skeleton at 30 fps.
pub fn retarget(path: &Path, source: &Motion) -> Result<Retargeted, IoError> {
    let sk = &source.skeleton;
    if source.num_frames() == 0 {
        return Err(IoError::invalid(path, "the clip has zero frames"));
    }
    let map = map_skeleton(path, sk)?;
    let src = map.source;
    let s_hips = src[rig::HIPS].expect("mapped");
    let s_chest = src[2].expect("mapped");
    let msk = rig::skeleton();
    let parents_s: Vec<Option<usize>> = sk.joints.iter().map(|j| j.parent).collect();

    // Up axis from the animation (the zero pose of Bandai-style rigs is not upright).
    let up_probe = src[rig::HEAD].unwrap_or(s_chest);
    let mut pose = WorldPose::default();
    let mut up_sum = Vec3::ZERO;
    let step = (source.num_frames() / 200).max(1);
    for f in (0..source.num_frames()).step_by(step) {
        world_pose(
            &parents_s,
            source.rotations(f),
            source.translations(f),
            &mut pose,
        );
        up_sum += (pose.positions[up_probe] - pose.positions[s_hips]).normalize_or_zero();
    }
    let up_mean = up_sum.try_normalize().unwrap_or(Vec3::Y);
    let a = up_mean.abs();
    if a.max_element() < 0.8 {
        return Err(IoError::invalid(
            path,
            format!(
                "cannot tell which axis is up: the head is on average along ({:.2}, {:.2}, {:.2}) from the hips",
                up_mean.x, up_mean.y, up_mean.z
            ),
        ));
    }
    let up_axis = if a.x >= a.y && a.x >= a.z {
        Vec3::X * up_mean.x.signum()
    } else if a.y >= a.z {
        Vec3::Y * up_mean.y.signum()
    } else {
        Vec3::Z * up_mean.z.signum()
    };
    let r_up = Quat::from_rotation_arc(up_axis, Vec3::Y);

    // Reference poses.
    let ref_local = reference_local_rotations();
    let frames_t = reference_frames();
    let mut t_pose = WorldPose::default();
    let t_parents: Vec<Option<usize>> = msk.joints.iter().map(|j| j.parent).collect();
    let t_offsets: Vec<Vec3> = msk.joints.iter().map(|j| j.offset).collect();
    world_pose(&t_parents, &ref_local, &t_offsets, &mut t_pose);
    let mut s_local: Vec<Quat> = vec![Quat::IDENTITY; sk.len()];
    if map.model_convention {
        for j in 0..rig::NUM_JOINTS {
            s_local[src[j].expect("mapped")] = ref_local[j];
        }
    }
    let s_offsets: Vec<Vec3> = sk.joints.iter().map(|j| j.offset).collect();
    let mut s_pose = WorldPose::default();
    world_pose(&parents_s, &s_local, &s_offsets, &mut s_pose);
    for (r, p) in s_pose.rotations.iter_mut().zip(s_pose.positions.iter_mut()) {
        *r = (r_up * *r).normalize();
        *p = r_up * *p;
    }

    // Scale from leg length.
    let leg =
        |p: &[Vec3], a: usize, b: usize, c: usize| (p[b] - p[a]).length() + (p[c] - p[b]).length();
    let model_leg = 0.5 * (leg(&t_pose.positions, 13, 14, 15) + leg(&t_pose.positions, 17, 18, 19));
    let sidx = |j: usize| src[j].expect("mapped");
    let source_leg = 0.5
        * (leg(&s_pose.positions, sidx(13), sidx(14), sidx(15))
            + leg(&s_pose.positions, sidx(17), sidx(18), sidx(19)));
    if !(source_leg.is_finite() && source_leg > 1e-6) {
        return Err(IoError::invalid(
            path,
            "the legs have zero length in the rest pose",
        ));
    }
    let scale = model_leg / source_leg;

    let frame_err = || {
        IoError::invalid(
            path,
            "the rest pose has no usable body frame (hips, chest and hip joints coincide)",
        )
    };
    let b_t = body_frame(&t_pose.positions, 0, 2, [(13, 17), (6, 10)]).ok_or_else(frame_err)?;
    let b_s = body_frame(
        &s_pose.positions,
        s_hips,
        s_chest,
        [(sidx(13), sidx(17)), (sidx(6), sidx(10))],
    )
    .ok_or_else(frame_err)?;
    let b = (b_s * b_t.inverse()).normalize();

    // Fixed per-joint alignment C[j].
    let mut align = [Quat::IDENTITY; rig::NUM_JOINTS];
    for j in 0..rig::NUM_JOINTS {
        let Some(s) = src[j] else { continue };
        let mut u_t = None;
        let mut u_s = None;
        let mut c = CHAIN_CHILD[j];
        while let Some(cj) = c {
            if let Some(cs) = src[cj] {
                let ds = s_pose.positions[cs] - s_pose.positions[s];
                if ds.length() > 1e-5 * source_leg {
                    u_s = ds.try_normalize();
                    u_t = (t_pose.positions[cj] - t_pose.positions[j]).try_normalize();
                    break;
                }
            }
            c = CHAIN_CHILD[cj];
        }
        if u_s.is_none() {
            u_s = source_tip(sk, &s_pose.positions, &s_pose.rotations, s);
            u_t = match CHAIN_CHILD[j] {
                Some(cj) => (t_pose.positions[cj] - t_pose.positions[j]).try_normalize(),
                None => msk.joints[j]
                    .end_site
                    .and_then(|e| (t_pose.rotations[j] * e).try_normalize()),
            };
        }
        let target_frame = b * frames_t[j];
        let swing = match (u_t, u_s) {
            (Some(ut), Some(us)) => {
                let ut = b * ut;
                if ut.dot(us) < -0.5 {
                    return Err(IoError::invalid(
                        path,
                        format!(
                            "the rest pose of {} ({}) points {:.0}° away from the model's T-pose: the zero pose is not a T- or A-pose, so bone twist cannot be matched",
                            sk.joints[s].name,
                            msk.joints[j].name,
                            ut.dot(us).clamp(-1.0, 1.0).acos().to_degrees()
                        ),
                    ));
                }
                Quat::from_rotation_arc(ut, us)
            }
            _ => Quat::IDENTITY,
        };
        align[j] = (s_pose.rotations[s].inverse() * swing * target_frame).normalize();
    }

    // Hip-joint midpoints, for placing the pelvis.
    let hip_mid_t_local = 0.5 * (msk.joints[13].offset + msk.joints[17].offset);

    let clip = resample(source, TARGET_FPS);
    let frames = clip.num_frames();
    let mut out = Motion::rest(msk.clone(), TARGET_FPS, frames);
    let mut g_t = [Quat::IDENTITY; rig::NUM_JOINTS];
    for f in 0..frames {
        world_pose(
            &parents_s,
            clip.rotations(f),
            clip.translations(f),
            &mut pose,
        );
        for j in 0..rig::NUM_JOINTS {
            g_t[j] = match (src[j], msk.joints[j].parent) {
                (Some(s), _) => (r_up * pose.rotations[s] * align[j]).normalize(),
                (None, Some(p)) => (g_t[p] * ref_local[j]).normalize(),
                (None, None) => unreachable!("hips are always mapped"),
            };
        }
        let hip_mid_s = 0.5 * (pose.positions[sidx(13)] + pose.positions[sidx(17)]);
        let root = scale * (r_up * hip_mid_s) - g_t[0] * hip_mid_t_local;
        let rots = out.rotations_mut(f);
        for j in 0..rig::NUM_JOINTS {
            rots[j] = match msk.joints[j].parent {
                Some(p) => (g_t[p].inverse() * g_t[j]).normalize(),
                None => g_t[j],
            };
        }
        out.translations_mut(f)[0] = root;
    }

    let name = |s: usize| sk.joints[s].name.clone();
    let mapped: Vec<usize> = src.iter().flatten().copied().collect();
    let report = RetargetReport {
        mapping: (0..rig::NUM_JOINTS)
            .map(|j| MappedJoint {
                model: msk.joints[j].name.clone(),
                source: src[j].map(name),
            })
            .collect(),
        unmapped: (0..sk.len())
            .filter(|s| !mapped.contains(s))
            .map(name)
            .collect(),
        skipped: map.skipped.iter().map(|&s| name(s)).collect(),
        above_root: map.above_root.iter().map(|&s| name(s)).collect(),
        filled: (0..rig::NUM_JOINTS)
            .filter(|&j| src[j].is_none())
            .map(|j| msk.joints[j].name.clone())
            .collect(),
        scale,
        source_leg_length: source_leg,
        model_leg_length: model_leg,
        up_axis: axis_name(up_axis),
        reference: if map.model_convention {
            "model reference T-pose (the source uses the model skeleton's joints)".to_string()
        } else {
            "source zero pose".to_string()
        },
        source_fps: source.fps,
        source_frames: source.num_frames(),
        fps: TARGET_FPS,
        frames,
    };
    Ok(Retargeted {
        motion: out,
        report,
    })
}
