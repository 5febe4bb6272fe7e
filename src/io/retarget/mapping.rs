//! Step 1, the mapping: which source joint drives each model joint, found by name and then by
//! structure (see the module doc of [`super`]).

use super::names::{classify_name, Kind, NameClass, Side};
use crate::io::IoError;
use crate::motion::rig;
use crate::motion::Skeleton;
use std::path::Path;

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
    let c = Candidates::new(sk);
    let mut src: [Option<usize>; rig::NUM_JOINTS] = [None; rig::NUM_JOINTS];
    let hips = c.best(&[Kind::Hips], None, None);
    src[rig::HIPS] = hips;
    let sides = [(Side::Left, 5usize, 13usize), (Side::Right, 9, 17)];
    for (side, arm0, leg0) in sides {
        map_arm(&c, side, arm0, hips, &mut src);
        map_leg(&c, side, leg0, hips, &mut src);
    }
    let mut problems = chain_order_problems(sk, &src);
    if let Some(p) = map_spine(&c, hips, &mut src) {
        problems.push(p);
    }
    check_mapped(path, &src, problems)?;
    Ok(SkeletonMapping {
        skipped: skipped_joints(sk, &src),
        above_root: joints_above_root(sk, &src),
        model_convention: uses_model_convention(sk, &src),
        source: src,
    })
}

/// The source joints a role can be given to, with what their names say and how deep they sit.
struct Candidates<'a> {
    sk: &'a Skeleton,
    classes: Vec<Option<NameClass>>,
    depth: Vec<usize>,
}

impl<'a> Candidates<'a> {
    fn new(sk: &'a Skeleton) -> Self {
        let n = sk.len();
        Candidates {
            sk,
            classes: sk.joints.iter().map(|j| classify_name(&j.name)).collect(),
            depth: (0..n)
                .map(|j| ancestors_inclusive(sk, j).len() - 1)
                .collect(),
        }
    }

    /// Best joint of the given kinds (in order of preference), side, optionally under a joint: the
    /// preferred alias first, then the one nearest the root.
    fn best(&self, kinds: &[Kind], side: Option<Side>, under: Option<usize>) -> Option<usize> {
        let n = self.sk.len();
        for &kind in kinds {
            let found = (0..n)
                .filter(|&j| {
                    self.classes[j].is_some_and(|c| c.kind == kind && c.side == side)
                        && under.is_none_or(|u| is_ancestor(self.sk, u, j))
                })
                .min_by_key(|&j| (self.classes[j].map(|c| c.priority), self.depth[j]));
            if found.is_some() {
                return found;
            }
        }
        None
    }
}

/// One arm (model joints `arm0` clavicle to `arm0 + 3` hand), each joint looked for below the one
/// above it. "Shoulder" is the upper arm only where the side has no `Arm`/`UpperArm` joint.
fn map_arm(
    c: &Candidates,
    side: Side,
    arm0: usize,
    hips: Option<usize>,
    src: &mut [Option<usize>; rig::NUM_JOINTS],
) {
    let s = Some(side);
    let has_upper_arm = c.best(&[Kind::UpperArm], s, hips).is_some();
    let (upper_kinds, clav_kinds): (&[Kind], &[Kind]) = if has_upper_arm {
        (&[Kind::UpperArm], &[Kind::Clavicle, Kind::ShoulderWord])
    } else {
        (&[Kind::ShoulderWord], &[Kind::Clavicle])
    };
    src[arm0 + 1] = c.best(upper_kinds, s, hips);
    src[arm0 + 2] = c.best(&[Kind::LowerArm], s, src[arm0 + 1].or(hips));
    src[arm0 + 3] = c.best(&[Kind::Hand], s, src[arm0 + 2].or(hips));
    src[arm0] = src[arm0 + 1].and_then(|ua| {
        c.best(clav_kinds, s, hips)
            .filter(|&cl| is_ancestor(c.sk, cl, ua))
    });
}

/// One leg (model joints `leg0` thigh to `leg0 + 3` toes), each joint looked for below the one
/// above it; toes only under a mapped foot.
fn map_leg(
    c: &Candidates,
    side: Side,
    leg0: usize,
    hips: Option<usize>,
    src: &mut [Option<usize>; rig::NUM_JOINTS],
) {
    let s = Some(side);
    src[leg0] = c.best(&[Kind::UpperLeg], s, hips);
    src[leg0 + 1] = c.best(&[Kind::LowerLeg], s, src[leg0].or(hips));
    src[leg0 + 2] = c.best(&[Kind::Foot], s, src[leg0 + 1].or(hips));
    src[leg0 + 3] = src[leg0 + 2].and_then(|f| c.best(&[Kind::Toes], s, Some(f)));
}

/// Chains must hang in the right order (a forearm below its upper arm and so on): one problem per
/// pair of mapped joints that does not.
fn chain_order_problems(sk: &Skeleton, src: &[Option<usize>; rig::NUM_JOINTS]) -> Vec<String> {
    let mut problems = Vec::new();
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
    problems
}

/// Spine, chest, neck and head by structure: the chest is where the two arms branch, the spine the
/// first joint above the hips on the way there, the neck the last joint before the head. Returns the
/// problem when the arms do not branch above the hips.
fn map_spine(
    c: &Candidates,
    hips: Option<usize>,
    src: &mut [Option<usize>; rig::NUM_JOINTS],
) -> Option<String> {
    let sk = c.sk;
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
            src[rig::HEAD] = c.best(&[Kind::Head], None, Some(branch));
            if let Some(head) = src[rig::HEAD] {
                src[3] = between(sk, branch, head).last().copied();
            } else {
                src[3] = c.best(&[Kind::Neck], None, Some(branch));
            }
        } else {
            return Some(format!(
                "the arms ({}, {}) do not branch from a joint above the hips ({})",
                sk.joints[l].name, sk.joints[r].name, sk.joints[h].name
            ));
        }
    } else if hips.is_some_and(|h| c.best(&[Kind::SpineLike], None, Some(h)).is_some()) {
        // Arms are missing (reported below); do not also report the spine, which exists by name.
        src[2] = hips.and_then(|h| c.best(&[Kind::SpineLike], None, Some(h)));
    }
    None
}

/// The mapping error, if any: missing essential joints first, then the other `problems`.
fn check_mapped(
    path: &Path,
    src: &[Option<usize>; rig::NUM_JOINTS],
    mut problems: Vec<String>,
) -> Result<(), IoError> {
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
    Ok(())
}

/// Skipped = between a mapped joint and its nearest mapped model ancestor (sorted, each once).
fn skipped_joints(sk: &Skeleton, src: &[Option<usize>; rig::NUM_JOINTS]) -> Vec<usize> {
    let msk = rig::skeleton();
    let mut skipped = Vec::new();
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
    skipped
}

/// The source hips' ancestors, top-down.
fn joints_above_root(sk: &Skeleton, src: &[Option<usize>; rig::NUM_JOINTS]) -> Vec<usize> {
    let hips = src[rig::HIPS].unwrap_or(0);
    let mut above_root = ancestors_inclusive(sk, hips);
    above_root.remove(0);
    above_root.reverse();
    above_root
}

/// Same names, same parents and the same bone directions as the model: then the zero pose is the
/// model's straight line, not a natural pose.
fn uses_model_convention(sk: &Skeleton, src: &[Option<usize>; rig::NUM_JOINTS]) -> bool {
    let msk = rig::skeleton();
    (0..rig::NUM_JOINTS).all(|j| {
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
    })
}
