//! The model's rig (its skeleton): the 21 animated joints of Bandai Namco dataset 2 (its static `joint_Root` is
//! dropped; `Hips` is the root and carries the translation). Centimetres, Y up. In its rest pose every
//! bone points along its parent's ±X, as in the data, so the rest pose is not a T-pose.

use super::{Joint, Skeleton};
use glam::Vec3;

/// (name, parent, rest offset) in topological order; offsets exactly as in the data set's files.
const JOINTS: [(&str, Option<usize>, [f32; 3]); 21] = [
    ("Hips", None, [0.0, 90.0, 0.0]),
    ("Spine", Some(0), [15.7357, 0.0, 0.0]),
    ("Chest", Some(1), [8.98455, -0.406207, 0.0]),
    ("Neck", Some(2), [16.3773, 0.0, 0.0]),
    ("Head", Some(3), [6.45672, 0.0, 0.0]),
    ("Shoulder_L", Some(2), [12.9942, -0.242716, 4.98039]),
    ("UpperArm_L", Some(5), [5.34809, 0.0, 0.0]),
    ("LowerArm_L", Some(6), [24.3286, 1.87007e-05, 0.0]),
    ("Hand_L", Some(7), [22.2916, 0.0, 0.0]),
    ("Shoulder_R", Some(2), [12.9945, -0.242716, -4.98039]),
    ("UpperArm_R", Some(9), [-5.34813, 0.0, 0.0]),
    ("LowerArm_R", Some(10), [-24.3289, 0.000322201, 0.0]),
    ("Hand_R", Some(11), [-22.2915, -0.000108084, 0.0]),
    ("UpperLeg_L", Some(0), [-2.19248, -6.46944, 0.0]),
    ("LowerLeg_L", Some(13), [39.0811, 0.0, -1.23785e-05]),
    ("Foot_L", Some(14), [40.9854, 0.0, -1.26872e-05]),
    ("Toes_L", Some(15), [11.7543, 0.0, 0.0]),
    ("UpperLeg_R", Some(0), [-2.19251, 6.46944, 0.0]),
    ("LowerLeg_R", Some(17), [-39.0811, -0.00228153, -0.0401928]),
    ("Foot_R", Some(18), [-40.9854, 0.0, 0.0]),
    ("Toes_R", Some(19), [-11.7543, 0.0, 0.0]),
];

pub const NUM_JOINTS: usize = 21;
pub const HIPS: usize = 0;
pub const HEAD: usize = 4;
pub const HAND_L: usize = 8;
pub const HAND_R: usize = 12;
pub const UPPER_LEG_L: usize = 13;
pub const LOWER_LEG_L: usize = 14;
pub const FOOT_L: usize = 15;
pub const TOES_L: usize = 16;
pub const UPPER_LEG_R: usize = 17;
pub const LOWER_LEG_R: usize = 18;
pub const FOOT_R: usize = 19;
pub const TOES_R: usize = 20;

/// Tip length given to leaf bones (the data's End Sites are zero-length, which draws nothing).
const LEAF_TIPS: [(&str, [f32; 3]); 5] = [
    ("Head", [15.0, 0.0, 0.0]),
    ("Hand_L", [8.0, 0.0, 0.0]),
    ("Hand_R", [-8.0, 0.0, 0.0]),
    ("Toes_L", [5.0, 0.0, 0.0]),
    ("Toes_R", [-5.0, 0.0, 0.0]),
];

pub fn skeleton() -> Skeleton {
    let joints = JOINTS
        .iter()
        .map(|&(name, parent, o)| Joint {
            name: name.to_string(),
            parent,
            offset: Vec3::from_array(o),
            end_site: LEAF_TIPS
                .iter()
                .find(|t| t.0 == name)
                .map(|t| Vec3::from_array(t.1)),
        })
        .collect();
    Skeleton { joints }
}

/// The model's own 21 joints, by name and in order (a generated motion, a dataset clip).
pub fn is_model_skeleton(s: &Skeleton) -> bool {
    s.len() == NUM_JOINTS && s.names().zip(joint_names()).all(|(a, b)| a == b)
}

pub fn joint_names() -> impl Iterator<Item = &'static str> {
    JOINTS.iter().map(|j| j.0)
}

pub fn index_of(name: &str) -> Option<usize> {
    JOINTS.iter().position(|j| j.0 == name)
}

/// Body parts of the style code (DESIGN.md "The model skeleton and features").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyPart {
    Legs,
    Spine,
    LeftArm,
    RightArm,
    Root,
}

/// One value per body part, indexed by [`BodyPart`]: the one container behind the document's part
/// lanes, the Score's and the compiled timeline's.
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct PerPart<T>(pub [T; 5]);

impl<T> PerPart<T> {
    pub fn from_fn(mut f: impl FnMut(BodyPart) -> T) -> Self {
        PerPart(BodyPart::ALL.map(&mut f))
    }

    /// `(part, value)` in [`BodyPart::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = (BodyPart, &T)> {
        BodyPart::ALL.into_iter().zip(self.0.iter())
    }

    pub fn map<U>(&self, mut f: impl FnMut(BodyPart, &T) -> U) -> PerPart<U> {
        PerPart::from_fn(|p| f(p, &self[p]))
    }
}

impl<T> std::ops::Index<BodyPart> for PerPart<T> {
    type Output = T;
    fn index(&self, p: BodyPart) -> &T {
        &self.0[p.index()]
    }
}

impl<T> std::ops::IndexMut<BodyPart> for PerPart<T> {
    fn index_mut(&mut self, p: BodyPart) -> &mut T {
        &mut self.0[p.index()]
    }
}

impl BodyPart {
    pub const ALL: [BodyPart; 5] = [
        BodyPart::Legs,
        BodyPart::Spine,
        BodyPart::LeftArm,
        BodyPart::RightArm,
        BodyPart::Root,
    ];

    /// Position in [`Self::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        match self {
            BodyPart::Legs => "legs",
            BodyPart::Spine => "spine",
            BodyPart::LeftArm => "left_arm",
            BodyPart::RightArm => "right_arm",
            BodyPart::Root => "root",
        }
    }

    /// Model-skeleton joints of this part. The root part is the Hips (plus the root trajectory, which
    /// lives in the feature vector, not in a joint).
    pub fn joints(self) -> &'static [usize] {
        match self {
            BodyPart::Legs => &[13, 14, 15, 16, 17, 18, 19, 20],
            BodyPart::Spine => &[1, 2, 3, 4],
            BodyPart::LeftArm => &[5, 6, 7, 8],
            BodyPart::RightArm => &[9, 10, 11, 12],
            BodyPart::Root => &[0],
        }
    }

    /// Which part a joint belongs to.
    pub fn of_joint(j: usize) -> BodyPart {
        BodyPart::ALL
            .into_iter()
            .find(|p| p.joints().contains(&j))
            .unwrap_or(BodyPart::Root)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_cover_every_joint_once() {
        let mut seen = [0; NUM_JOINTS];
        for p in BodyPart::ALL {
            for &j in p.joints() {
                seen[j] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
    }

    #[test]
    fn skeleton_is_ordered_and_named() {
        let s = skeleton();
        assert_eq!(s.len(), NUM_JOINTS);
        assert!(s.is_topologically_ordered());
        assert_eq!(s.joints[FOOT_L].name, "Foot_L");
        assert_eq!(s.joints[TOES_R].name, "Toes_R");
        assert_eq!(s.joints[HAND_L].name, "Hand_L");
    }
}
