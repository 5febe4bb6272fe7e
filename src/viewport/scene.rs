//! What the viewport draws, as plain data, and the non-UI helpers that build it from a [`Motion`].
//! The renderer never evaluates motion: callers (the app, the preview worker) hand it poses.

use super::camera::Aabb;
use super::playback::{GhostFrame, Ghosts};
use crate::motion::rig::{self, BodyPart};
use crate::motion::{features, Motion, Skeleton};
use eframe::egui::Color32;
use glam::Vec3;
use std::ops::Range;

/// A bone from a leaf joint to its tip, in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndSite {
    pub joint: usize,
    pub tip: Vec3,
    /// Radius in centimetres: the head gets a head-sized capsule, fingers and toes thin ones.
    pub radius: f32,
}

/// One posed skeleton in world space (centimetres, Y up).
#[derive(Clone, Debug, PartialEq)]
pub struct SkeletonInstance {
    pub positions: Vec<Vec3>,
    pub parents: Vec<Option<usize>>,
    /// Opaque colour per joint; the bone from a joint's parent to it takes the joint's colour.
    pub colors: Vec<Color32>,
    /// Extra bones from a leaf joint to its tip (head top, finger tips, toe tips).
    pub end_sites: Vec<EndSite>,
    /// 1 for the pose itself, below 1 for ghosts (drawn blended, after everything opaque).
    pub alpha: f32,
    /// Bone radius in centimetres (joints are drawn a little larger).
    pub radius: f32,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub skeletons: Vec<SkeletonInstance>,
    /// Polyline on the ground; each point carries the colour of the segment that starts at it.
    pub trajectory: Vec<(Vec3, Color32)>,
    /// Foot contacts to mark on the ground.
    pub contacts: Vec<Vec3>,
}

impl Scene {
    /// Box around the opaque skeletons (falling back to all of them) and their end sites: what
    /// "frame the character" should fit.
    pub fn bounds(&self) -> Option<Aabb> {
        let opaque = self.skeletons.iter().filter(|s| s.alpha >= 1.0);
        let pick: Vec<&SkeletonInstance> = if opaque.clone().next().is_some() {
            opaque.collect()
        } else {
            self.skeletons.iter().collect()
        };
        Aabb::from_points(pick.into_iter().flat_map(|s| {
            s.positions
                .iter()
                .copied()
                .chain(s.end_sites.iter().map(|e| e.tip))
        }))
    }

    /// Root of the first opaque skeleton: what follow-character tracks.
    pub fn focus(&self) -> Option<Vec3> {
        self.skeletons
            .iter()
            .find(|s| s.alpha >= 1.0)
            .or(self.skeletons.first())
            .and_then(|s| s.positions.first().copied())
    }
}

/// Body-part colours, on the figure and on the timeline's part lanes: saturated enough to tell left
/// from right at a glance, similar lightness so no part dominates. Left arm warm, right arm cool (the
/// usual animation-tool convention).
#[derive(Clone, Debug, PartialEq)]
pub struct Palette {
    pub legs: Color32,
    pub spine: Color32,
    pub left_arm: Color32,
    pub right_arm: Color32,
    pub root: Color32,
}

impl Default for Palette {
    fn default() -> Self {
        Palette {
            legs: Color32::from_rgb(90, 170, 230),
            spine: Color32::from_rgb(185, 160, 235),
            left_arm: Color32::from_rgb(235, 185, 60),
            right_arm: Color32::from_rgb(90, 200, 120),
            root: Color32::from_rgb(230, 80, 90),
        }
    }
}

impl Palette {
    pub fn color(&self, part: BodyPart) -> Color32 {
        match part {
            BodyPart::Legs => self.legs,
            BodyPart::Spine => self.spine,
            BodyPart::LeftArm => self.left_arm,
            BodyPart::RightArm => self.right_arm,
            BodyPart::Root => self.root,
        }
    }
}

/// Body part of joint `j`: exact for the model skeleton, guessed from common joint names
/// (CMU, Mixamo, …) for any other BVH skeleton.
pub fn part_of(skeleton: &Skeleton, j: usize) -> BodyPart {
    if rig::is_model_skeleton(skeleton) {
        return BodyPart::of_joint(j);
    }
    if skeleton.joints[j].parent.is_none() {
        return BodyPart::Root;
    }
    let name = &skeleton.joints[j].name;
    let lower = name.to_ascii_lowercase();
    let has = |ws: &[&str]| ws.iter().any(|w| lower.contains(w));
    if has(&[
        "leg", "foot", "toe", "thigh", "knee", "ankle", "hip", "shin", "calf",
    ]) {
        return BodyPart::Legs;
    }
    const ARM: [&str; 13] = [
        "arm", "hand", "shoulder", "clavicle", "collar", "finger", "thumb", "wrist", "elbow",
        "index", "pinky", "middle", "ring",
    ];
    if has(&ARM) {
        // "LeftHand", "Hand_L", "l_hand", CMU's "lhand"/"LThumb": a side word or a one-letter prefix.
        let prefixed = |c: char| {
            lower
                .strip_prefix(c)
                .map(|r| r.trim_start_matches('_'))
                .is_some_and(|r| ARM.iter().any(|w| r.starts_with(w)))
        };
        let left = lower.contains("left") || lower.ends_with("_l") || lower.contains("_l_");
        let left = left || prefixed('l');
        return if left {
            BodyPart::LeftArm
        } else {
            BodyPart::RightArm
        };
    }
    BodyPart::Spine
}

/// Pose of `motion` at `frame` as a drawable skeleton; joint positions are exactly
/// `motion.world_pose(frame).positions`.
pub fn skeleton_instance(
    motion: &Motion,
    frame: usize,
    palette: &Palette,
    alpha: f32,
) -> SkeletonInstance {
    let pose = motion.world_pose(frame.min(motion.num_frames().saturating_sub(1)));
    let sk = &motion.skeleton;
    let colors = (0..sk.len())
        .map(|j| palette.color(part_of(sk, j)))
        .collect();
    let radius = bone_radius(sk);
    let end_sites = sk
        .joints
        .iter()
        .enumerate()
        .filter_map(|(j, joint)| {
            let tip = joint.end_site?;
            let is_head = joint.name.to_ascii_lowercase().contains("head");
            (tip.length_squared() > 1e-6).then(|| EndSite {
                joint: j,
                tip: pose.positions[j] + pose.rotations[j] * tip,
                radius: radius * if is_head { 2.2 } else { 0.8 },
            })
        })
        .collect();
    SkeletonInstance {
        positions: pose.positions,
        parents: motion.parents(),
        colors,
        end_sites,
        alpha,
        radius,
    }
}

/// Bones a thirtieth of the skeleton's height: about 3 cm for a 170 cm character, and still in
/// proportion for skeletons authored in other units.
fn bone_radius(sk: &Skeleton) -> f32 {
    let rest = sk.rest_positions();
    let h = Aabb::from_points(rest)
        .map(|b| (b.max - b.min).max_element())
        .unwrap_or(170.0);
    (h / 60.0).clamp(0.2, 50.0)
}

/// How [`from_motion`] dresses the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneOptions {
    pub palette: Palette,
    pub ghosts: Ghosts,
    /// Trajectory colours by frame range; frames outside every range get `trajectory_color`.
    pub trajectory_segments: Vec<(Range<usize>, Color32)>,
    pub trajectory_color: Color32,
    pub show_trajectory: bool,
    pub show_contacts: bool,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            palette: Palette::default(),
            ghosts: Ghosts::default(),
            trajectory_segments: Vec::new(),
            trajectory_color: Color32::from_rgb(250, 210, 70),
            show_trajectory: true,
            show_contacts: true,
        }
    }
}

/// Ghost look: the part colour washed towards white, fading with distance from the current frame.
pub fn ghost_style(palette: &Palette, g: &GhostFrame) -> (Palette, f32) {
    let wash = |c: Color32| {
        let t = 0.55;
        let tint = if g.past {
            [200.0, 215.0, 255.0]
        } else {
            [255.0, 235.0, 205.0]
        };
        let m = |a: u8, b: f32| (a as f32 * (1.0 - t) + b * t) as u8;
        Color32::from_rgb(m(c.r(), tint[0]), m(c.g(), tint[1]), m(c.b(), tint[2]))
    };
    let p = Palette {
        legs: wash(palette.legs),
        spine: wash(palette.spine),
        left_arm: wash(palette.left_arm),
        right_arm: wash(palette.right_arm),
        root: wash(palette.root),
    };
    (p, 0.10 + 0.22 * g.weight)
}

/// The scene for `frame`: the pose, its ghosts, the root trajectory and (model skeleton only) the
/// planted feet.
pub fn from_motion(motion: &Motion, frame: usize, opts: &SceneOptions) -> Scene {
    let n = motion.num_frames();
    if n == 0 {
        return Scene::default();
    }
    let frame = frame.min(n - 1);
    let mut skeletons = vec![skeleton_instance(motion, frame, &opts.palette, 1.0)];
    for g in opts.ghosts.select(frame, n) {
        let (palette, alpha) = ghost_style(&opts.palette, &g);
        skeletons.push(skeleton_instance(motion, g.frame, &palette, alpha));
    }
    let trajectory = if opts.show_trajectory {
        trajectory(motion, &opts.trajectory_segments, opts.trajectory_color)
    } else {
        Vec::new()
    };
    let contacts = if opts.show_contacts {
        contacts(motion, frame)
    } else {
        Vec::new()
    };
    Scene {
        skeletons,
        trajectory,
        contacts,
    }
}

/// Root (hips) path projected on the ground, one point per frame, coloured by the first segment
/// whose frame range holds the frame.
pub fn trajectory(
    motion: &Motion,
    segments: &[(Range<usize>, Color32)],
    default: Color32,
) -> Vec<(Vec3, Color32)> {
    (0..motion.num_frames())
        .map(|f| {
            let p = motion.root_position(f);
            let c = segments
                .iter()
                .find(|(r, _)| r.contains(&f))
                .map_or(default, |s| s.1);
            (Vec3::new(p.x, 0.0, p.z), c)
        })
        .collect()
}

/// Ground points under the planted feet at `frame` (the feature vector's contact rule).
pub fn contacts(motion: &Motion, frame: usize) -> Vec<Vec3> {
    let n = motion.num_frames();
    if !rig::is_model_skeleton(&motion.skeleton) || n == 0 {
        return Vec::new();
    }
    // The rule looks one frame ahead (or back at the end), so two frames of FK are enough.
    let (a, b) = if frame + 1 < n {
        (frame, frame + 1)
    } else {
        (frame.saturating_sub(1), frame)
    };
    let mut pos = motion.world_pose(a).positions;
    pos.extend(motion.world_pose(b).positions);
    let pair = if a == b { 1 } else { 2 };
    let c = features::foot_contacts(&pos, pair)[if frame == a { 0 } else { pair - 1 }];
    let at = |j: usize| {
        let p = pos[(frame - a) * rig::NUM_JOINTS + j];
        Vec3::new(p.x, 0.0, p.z)
    };
    let mut out = Vec::new();
    if c[0] {
        out.push(at(rig::FOOT_L).lerp(at(rig::TOES_L), 0.5));
    }
    if c[1] {
        out.push(at(rig::FOOT_R).lerp(at(rig::TOES_R), 0.5));
    }
    out
}
