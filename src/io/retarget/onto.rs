//! Retargeting the other way: a motion on the model skeleton onto a user's character (a BVH rig or
//! a skinned glTF/GLB), so the export carries the character's joint names, hierarchy and rest pose.
//!
//! It is the inverse of the inbound retarget, with the character in the source's place: the same
//! mapping, up axis, leg-length scale and per-joint alignment `C[j]` are fitted on the character's
//! reference pose (a BVH rig's zero pose, a glTF skin's bind pose), and then per frame
//! `G_s[src(j)] = R_up⁻¹ · G_t[j] · C[j]⁻¹`, so every mapped bone keeps the world direction it has on
//! the model. Joints the mapping does not drive (fingers, twist bones, joints skipped between two
//! mapped ones, joints above the hips) keep their reference-pose local rotation. The hip joints'
//! midpoint follows the model's divided by the scale, so a character with longer legs takes longer
//! strides and its feet meet the floor where the model's did. Retargeting the result back
//! ([`super::retarget`]) gives the model motion again.

use super::{map_skeleton, Rigs, TARGET_FPS};
use crate::io::gltf_read::GltfRig;
use crate::io::{bvh, gltf_read, IoError};
use crate::motion::fk::{world_pose, WorldPose};
use crate::motion::{rig, Motion, Skeleton};
use glam::Quat;
use std::path::{Path, PathBuf};

/// What a character was read from.
#[derive(Clone, Debug, PartialEq)]
pub enum CharacterFile {
    Bvh,
    /// A glTF or GLB file, and where its joints are, so an export can go into a copy of it.
    Gltf(GltfRig),
}

/// A target rig: its skeleton and the local rotations of its reference pose.
#[derive(Clone, Debug)]
pub struct Character {
    pub path: PathBuf,
    pub file: CharacterFile,
    pub skeleton: Skeleton,
    /// Local rotation of every joint in the reference pose.
    pub rest: Vec<Quat>,
}

impl Character {
    /// A BVH rig (its zero pose is the reference, as for style references) or a .glb/.gltf file
    /// (its first skin's joints in their bind pose); the mapping is checked here, so a file that
    /// is not a humanoid is refused when it is chosen, not at export.
    pub fn load(path: &Path) -> Result<Character, IoError> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let (file, skeleton, rest) = match ext.as_str() {
            "bvh" => {
                let clip = bvh::read_file(path)?;
                let n = clip.motion.skeleton.len();
                (
                    CharacterFile::Bvh,
                    clip.motion.skeleton,
                    vec![Quat::IDENTITY; n],
                )
            }
            "glb" | "gltf" => {
                let (m, rig) = gltf_read::read_rest_pose(path)?;
                let rest = m.rotations(0).to_vec();
                (CharacterFile::Gltf(rig), m.skeleton, rest)
            }
            _ => {
                return Err(IoError::invalid(
                    path,
                    "a character is a .bvh, .glb or .gltf file",
                ))
            }
        };
        let character = Character {
            path: path.to_path_buf(),
            file,
            skeleton,
            rest,
        };
        character.fit()?;
        Ok(character)
    }

    fn fit(&self) -> Result<Fitted<'_>, IoError> {
        let map = map_skeleton(&self.path, &self.skeleton)?;
        // The reference pose: the model's reference T-pose where the character uses the model's
        // own joints (their zero pose is the model's degenerate line), else its own.
        let mut rest = self.rest.clone();
        if map.model_convention {
            let ref_local = super::reference_local_rotations();
            for (j, s) in map.source.iter().enumerate() {
                if let Some(s) = *s {
                    rest[s] = ref_local[j];
                }
            }
        }
        let mut rigs = Rigs::new(&self.path, &self.skeleton, &map);
        rigs.rest_s = rest.clone();
        // The up axis is read from that pose standing still.
        let mut clip = Motion::rest(self.skeleton.clone(), TARGET_FPS, 1);
        clip.rotations_mut(0).copy_from_slice(&rest);
        let fit = rigs.fit(&clip, &map)?;
        let mut driver = vec![None; self.skeleton.len()];
        for (j, s) in map.source.iter().enumerate() {
            if let Some(s) = *s {
                driver[s] = Some(j);
            }
        }
        Ok(Fitted {
            r_up_inv: fit.r_up.inverse(),
            align_inv: fit.align.map(|q| q.inverse()),
            scale: fit.scale,
            hips: [rigs.sidx(rig::UPPER_LEG_L), rigs.sidx(rig::UPPER_LEG_R)],
            driver,
            rest,
            sk: &self.skeleton,
        })
    }

    /// Model joint names beside the character joints that take their motion, for `inspect`-style
    /// reports and the app's character line.
    pub fn mapped_joints(&self) -> Result<Vec<(String, String)>, IoError> {
        let map = map_skeleton(&self.path, &self.skeleton)?;
        let msk = rig::skeleton();
        Ok(map
            .source
            .iter()
            .enumerate()
            .filter_map(|(j, s)| {
                s.map(|s| {
                    (
                        msk.joints[j].name.clone(),
                        self.skeleton.joints[s].name.clone(),
                    )
                })
            })
            .collect())
    }
}

/// What is fixed for a character, found once.
struct Fitted<'a> {
    r_up_inv: Quat,
    align_inv: [Quat; rig::NUM_JOINTS],
    /// Model leg length over the character's.
    scale: f32,
    /// The character's two hip joints.
    hips: [usize; 2],
    /// Per character joint, the model joint that drives it.
    driver: Vec<Option<usize>>,
    /// Per character joint, the local rotation it keeps where no model joint drives it.
    rest: Vec<Quat>,
    sk: &'a Skeleton,
}

/// `motion` (on the model skeleton) on `character`'s skeleton, at the motion's frame rate.
pub fn onto(character: &Character, motion: &Motion) -> Result<Motion, IoError> {
    onto_fitted(character, &character.fit()?, motion)
}

fn onto_fitted(
    character: &Character,
    fit: &Fitted<'_>,
    motion: &Motion,
) -> Result<Motion, IoError> {
    if !rig::is_model_skeleton(&motion.skeleton) {
        return Err(IoError::invalid(
            &character.path,
            "only a motion on the model skeleton can be put on a character",
        ));
    }
    let sk = fit.sk;
    let parents_t: Vec<Option<usize>> = motion.skeleton.joints.iter().map(|j| j.parent).collect();
    let parents_s: Vec<Option<usize>> = sk.joints.iter().map(|j| j.parent).collect();
    let frames = motion.num_frames();
    let mut out = Motion::rest(sk.clone(), motion.fps, frames);
    let (mut model, mut posed) = (WorldPose::default(), WorldPose::default());
    let mut world = vec![Quat::IDENTITY; sk.len()];
    for f in 0..frames {
        world_pose(
            &parents_t,
            motion.rotations(f),
            motion.translations(f),
            &mut model,
        );
        for s in 0..sk.len() {
            world[s] = match (fit.driver[s], parents_s[s]) {
                (Some(j), _) => (fit.r_up_inv * model.rotations[j] * fit.align_inv[j]).normalize(),
                (None, Some(p)) => (world[p] * fit.rest[s]).normalize(),
                (None, None) => fit.rest[s],
            };
        }
        let rots = out.rotations_mut(f);
        for s in 0..sk.len() {
            rots[s] = match parents_s[s] {
                Some(p) => (world[p].inverse() * world[s]).normalize(),
                None => world[s],
            };
        }
        // The hip midpoint where the model's is, in the character's units and axes; world
        // positions move with the root's translation one for one.
        let want = fit.r_up_inv
            * (0.5 * (model.positions[rig::UPPER_LEG_L] + model.positions[rig::UPPER_LEG_R])
                / fit.scale);
        world_pose(
            &parents_s,
            out.rotations(f),
            out.translations(f),
            &mut posed,
        );
        let have = 0.5 * (posed.positions[fit.hips[0]] + posed.positions[fit.hips[1]]);
        out.translations_mut(f)[0] += want - have;
    }
    if out.rotations.iter().any(|q| !q.is_finite())
        || out.translations.iter().any(|t| !t.is_finite())
    {
        return Err(IoError::invalid(
            &character.path,
            "retargeting onto this character gave values that are not finite",
        ));
    }
    Ok(out)
}

/// [`onto`], with every length times the leg-length scale: the character at the model's size, as
/// the viewport draws it beside the model's own figure (a rig in inches or metres reads the same).
pub fn onto_at_model_scale(character: &Character, motion: &Motion) -> Result<Motion, IoError> {
    let fit = character.fit()?;
    let scale = fit.scale;
    let mut m = onto_fitted(character, &fit, motion)?;
    for j in &mut m.skeleton.joints {
        j.offset *= scale;
        j.end_site = j.end_site.map(|e| e * scale);
    }
    for t in &mut m.translations {
        *t *= scale;
    }
    Ok(m)
}
