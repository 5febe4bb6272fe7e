//! Left/right mirroring through the body's sagittal plane (world x → −x), with the skeleton's own
//! left/right pairs swapped.
//!
//! A world-space reflection M of a pose is G'ⱼ = M·G_{s(j)}·Aⱼ, where s swaps left and right and Aⱼ is a
//! reflection in joint j's own frame that keeps the result a rotation. In local terms that is
//! L'ⱼ = R_{p(j)}·L_{s(j)}·Rⱼ with Rⱼ = −Aⱼ a half turn (or the identity), and the world's R = −M, a half
//! turn about X. Positions come out mirrored exactly whatever the Aⱼ; the Aⱼ decide each joint's twist.
//! They depend on how the skeleton's joint frames were set up, which rest offsets alone cannot tell for
//! single-child joints, so for the model skeleton they were fitted on the data set: the choice that maps
//! each joint's mean rotation onto its partner's (every choice is within 16° there, every other ≥ 164°).

use super::{Motion, Skeleton};
use glam::{Quat, Vec3};
use std::f32::consts::PI;

/// The half-turn Rⱼ = −Aⱼ of each joint's mirror.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HalfTurn {
    X,
    Y,
    Z,
    /// Aⱼ = −I: a point reflection, the usual case for limb joints whose two sides point along ±X.
    None,
}

impl HalfTurn {
    pub fn quat(self) -> Quat {
        match self {
            HalfTurn::X => Quat::from_rotation_x(PI),
            HalfTurn::Y => Quat::from_rotation_y(PI),
            HalfTurn::Z => Quat::from_rotation_z(PI),
            HalfTurn::None => Quat::IDENTITY,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct MirrorTable {
    /// Mirror partner of each joint (itself for joints on the mid line).
    pub swap: Vec<usize>,
    pub turns: Vec<HalfTurn>,
}

/// Left/right partner by name: `_L`/`_R`, `Left`/`Right` and `L`/`R` prefixes.
pub fn partners_by_name(skeleton: &Skeleton) -> Vec<usize> {
    let flip = |n: &str| -> String {
        for (a, b) in [("_L", "_R"), ("_R", "_L"), (".L", ".R"), (".R", ".L")] {
            if let Some(s) = n.strip_suffix(a) {
                return format!("{s}{b}");
            }
        }
        for (a, b) in [
            ("Left", "Right"),
            ("Right", "Left"),
            ("left", "right"),
            ("right", "left"),
            ("L", "R"),
            ("R", "L"),
        ] {
            if let Some(s) = n.strip_prefix(a) {
                return format!("{b}{s}");
            }
        }
        n.to_string()
    };
    (0..skeleton.len())
        .map(|j| {
            skeleton
                .index_of(&flip(&skeleton.joints[j].name))
                .unwrap_or(j)
        })
        .collect()
}

impl MirrorTable {
    /// The table of the 21-joint model skeleton (see the module comment for how the turns were chosen).
    pub fn model() -> MirrorTable {
        let sk = super::rig::skeleton();
        let turns = sk
            .joints
            .iter()
            .map(|j| match j.name.as_str() {
                "Hips" => HalfTurn::Y,
                "Spine" | "Chest" | "Neck" | "Head" => HalfTurn::Z,
                _ => HalfTurn::None,
            })
            .collect();
        MirrorTable {
            swap: partners_by_name(&sk),
            turns,
        }
    }
}

/// The mirror image of a clip; its non-root translations become the mirrored partners' ones.
pub fn mirror(motion: &Motion, table: &MirrorTable) -> Motion {
    let n = motion.num_joints();
    assert_eq!(table.swap.len(), n, "mirror table is for another skeleton");
    let parents = motion.parents();
    let world = HalfTurn::X.quat();
    let turn: Vec<Quat> = table.turns.iter().map(|t| t.quat()).collect();
    let parent_turn: Vec<Quat> = parents
        .iter()
        .map(|p| p.map_or(world, |p| turn[p]))
        .collect();
    let mut out = motion.clone();
    for f in 0..motion.num_frames() {
        let (rots, trans) = (motion.rotations(f), motion.translations(f));
        let base = f * n;
        for j in 0..n {
            let s = table.swap[j];
            out.rotations[base + j] = (parent_turn[j] * rots[s] * turn[j]).normalize();
            // t' = A_p · t_s = −(R_p · t_s)
            out.translations[base + j] = -(parent_turn[j] * trans[s]);
        }
    }
    out
}

/// Mirror of a world position (for tests and for callers outside a clip).
pub fn mirror_point(p: Vec3) -> Vec3 {
    Vec3::new(-p.x, p.y, p.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_partners() {
        let t = MirrorTable::model();
        let sk = crate::motion::rig::skeleton();
        assert_eq!(sk.joints[t.swap[crate::motion::rig::HAND_L]].name, "Hand_R");
        assert_eq!(t.swap[0], 0);
        for (j, &s) in t.swap.iter().enumerate() {
            assert_eq!(t.swap[s], j);
        }
    }
}
