//! Reading a glTF or GLB file's skeleton and first animation as a [`Motion`], so that `inspect` (and
//! anything that takes a clip) reads the app's own exports and rigs from other tools.
//!
//! The joints are the first skin's (a character's bones), else the largest node tree of the scene
//! (a skeleton-only file such as ours). Each joint's local transform is its node's rest transform with
//! the animated channels in its place; a node's scale is not kept (a [`Motion`] has none), except that
//! a uniform scale above the joints (Mixamo's 0.01 armature) is folded into every length. glTF is in
//! metres and a [`Motion`] in centimetres.

use super::IoError;
use crate::motion::{Joint, Motion, Skeleton};
use ::gltf::animation::{util::ReadOutputs, Interpolation, Property};
use glam::{Mat4, Quat, Vec3};
use std::io::Read;
use std::path::Path;

/// Largest glTF or GLB file read (the BVH limit).
pub const MAX_FILE_BYTES: u64 = super::bvh::MAX_FILE_BYTES;

/// Metres (glTF) to centimetres (our clips).
const M_TO_CM: f32 = 100.0;

/// Where a file's joints are: what writing an animation back into a copy of it needs.
#[derive(Clone, Debug, PartialEq)]
pub struct GltfRig {
    /// The node of each joint, in joint order.
    pub nodes: Vec<usize>,
    /// The transform of the nodes above the root joint, folded into the root (and its scale into
    /// every length) when read.
    pub above_scale: f32,
    pub above_rotation: Quat,
    /// Metres.
    pub above_translation: Vec3,
}

/// The skeleton and first animation of a .gltf or .glb file, sampled at its own key rate.
pub fn read_file(path: &Path) -> Result<Motion, IoError> {
    read(path, true).map(|(m, _)| m)
}

/// The skeleton in its rest (bind) pose, one frame, whatever animation the file holds, and where
/// its joints are: a character to retarget onto and to write back into.
pub fn read_rest_pose(path: &Path) -> Result<(Motion, GltfRig), IoError> {
    read(path, false)
}

fn read(path: &Path, animated: bool) -> Result<(Motion, GltfRig), IoError> {
    let file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| IoError::io(path, e))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(IoError::invalid(
            path,
            format!("file is larger than the {MAX_FILE_BYTES} byte limit"),
        ));
    }
    let bad = |m: String| IoError::invalid(path, m);
    let gltf = ::gltf::Gltf::from_slice(&bytes).map_err(|e| bad(format!("not glTF: {e}")))?;
    let base = path.parent().filter(|p| !p.as_os_str().is_empty());
    let buffers = ::gltf::import_buffers(&gltf.document, base, gltf.blob.clone())
        .map_err(|e| bad(format!("cannot read its buffers: {e}")))?;
    from_document(&gltf.document, &buffers, animated).map_err(bad)
}

fn from_document(
    doc: &::gltf::Document,
    buffers: &[::gltf::buffer::Data],
    animated: bool,
) -> Result<(Motion, GltfRig), String> {
    let n = doc.nodes().count();
    let mut parent = vec![None; n];
    for node in doc.nodes() {
        for c in node.children() {
            parent[c.index()] = Some(node.index());
        }
    }
    let chosen = joint_nodes(doc, &parent)?;
    let inside = |i: usize| chosen.contains(&i);
    // Depth-first from the root, so parents come before children.
    let root = chosen
        .iter()
        .copied()
        .find(|&j| !parent[j].is_some_and(inside))
        .ok_or("the joints form no tree")?;
    if chosen
        .iter()
        .filter(|&&j| !parent[j].is_some_and(inside))
        .count()
        > 1
    {
        return Err("the skin's joints have more than one root".into());
    }
    let nodes: Vec<::gltf::Node> = doc.nodes().collect();
    // Pre-order, children in file order: a BVH's order, so our own exports read back joint for
    // joint.
    let mut order = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut stack = vec![root];
    while let Some(j) = stack.pop() {
        // A malformed file can name a node twice; each joint is read once.
        if !seen.insert(j) {
            continue;
        }
        order.push(j);
        let kids: Vec<usize> = nodes[j]
            .children()
            .map(|c| c.index())
            .filter(|&c| inside(c))
            .collect();
        stack.extend(kids.into_iter().rev());
    }
    let slot: std::collections::HashMap<usize, usize> =
        order.iter().enumerate().map(|(s, &j)| (j, s)).collect();
    // What sits above the root: its translation and rotation move the root, its scale every length.
    let mut above = Mat4::IDENTITY;
    let mut a = parent[root];
    while let Some(p) = a {
        above = Mat4::from_cols_array_2d(&nodes[p].transform().matrix()) * above;
        a = parent[p];
    }
    let (above_scale, above_rot, above_pos) = above.to_scale_rotation_translation();
    let unit = M_TO_CM * above_scale.x;
    let rest: Vec<(Vec3, Quat)> = order
        .iter()
        .map(|&j| {
            let (t, r, _) = nodes[j].transform().decomposed();
            (Vec3::from(t), Quat::from_array(r).normalize())
        })
        .collect();
    let joints = order
        .iter()
        .enumerate()
        .map(|(s, &j)| Joint {
            name: nodes[j]
                .name()
                .map(str::to_string)
                .unwrap_or_else(|| format!("node{j}")),
            parent: parent[j].and_then(|p| slot.get(&p).copied()),
            offset: rest[s].0 * unit,
            end_site: None,
        })
        .collect();
    let skeleton = Skeleton { joints };

    let mut tracks: Vec<Track> = Vec::new();
    if let Some(anim) = doc.animations().next().filter(|_| animated) {
        for ch in anim.channels() {
            let Some(&s) = slot.get(&ch.target().node().index()) else {
                continue;
            };
            let reader = ch.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let times: Vec<f32> = reader
                .read_inputs()
                .ok_or("an animation channel has no key times")?
                .collect();
            let cubic = ch.sampler().interpolation() == Interpolation::CubicSpline;
            let step = ch.sampler().interpolation() == Interpolation::Step;
            let values: Vec<[f32; 4]> = match (ch.target().property(), reader.read_outputs()) {
                (Property::Translation, Some(ReadOutputs::Translations(v))) => {
                    v.map(|t| [t[0], t[1], t[2], 0.0]).collect()
                }
                (Property::Rotation, Some(ReadOutputs::Rotations(v))) => v.into_f32().collect(),
                _ => continue,
            };
            // A cubic spline key is (in-tangent, value, out-tangent): keep the values.
            let values: Vec<[f32; 4]> = if cubic {
                values.chunks(3).filter_map(|c| c.get(1).copied()).collect()
            } else {
                values
            };
            if values.len() != times.len()
                || times.is_empty()
                || times.iter().any(|t| !t.is_finite())
            {
                return Err(format!(
                    "animation channel of joint {} has {} keys for {} times",
                    s,
                    values.len(),
                    times.len()
                ));
            }
            tracks.push(Track {
                joint: s,
                rotation: ch.target().property() == Property::Rotation,
                step,
                times,
                values,
            });
        }
    }
    let (start, end, fps) = key_rate(&tracks);
    let frames = ((end - start) * fps).round() as usize + 1;
    if frames > 10_000_000 {
        return Err(format!("its animation would be {frames} frames"));
    }
    let mut motion = Motion::rest(skeleton, fps, frames);
    for f in 0..frames {
        let time = start + f as f32 / fps;
        let rots = motion.rotations_mut(f);
        for (s, r) in rest.iter().enumerate() {
            rots[s] = r.1;
        }
        for tr in tracks.iter().filter(|t| t.rotation) {
            rots[tr.joint] = Quat::from_array(tr.sample(time)).normalize();
        }
        rots[0] = above_rot * rots[0];
        let tm = motion.translations_mut(f);
        for (s, r) in rest.iter().enumerate() {
            tm[s] = r.0 * unit;
        }
        for tr in tracks.iter().filter(|t| !t.rotation) {
            let v = tr.sample(time);
            tm[tr.joint] = Vec3::new(v[0], v[1], v[2]) * unit;
        }
        tm[0] = above_rot * tm[0] + above_pos * M_TO_CM;
    }
    if motion.rotations.iter().any(|q| !q.is_finite())
        || motion.translations.iter().any(|t| !t.is_finite())
    {
        return Err("its transforms hold values that are not finite".into());
    }
    let rig = GltfRig {
        nodes: order,
        above_scale: above_scale.x,
        above_rotation: above_rot,
        above_translation: above_pos,
    };
    Ok((motion, rig))
}

/// The first skin's joints, else the nodes of the scene's largest tree.
fn joint_nodes(doc: &::gltf::Document, parent: &[Option<usize>]) -> Result<Vec<usize>, String> {
    if let Some(skin) = doc.skins().next() {
        return Ok(skin.joints().map(|j| j.index()).collect());
    }
    let roots: Vec<usize> = (0..parent.len()).filter(|&i| parent[i].is_none()).collect();
    let tree = |r: usize| -> Vec<usize> {
        let mut out = vec![r];
        let mut k = 0;
        while k < out.len() {
            let node = doc.nodes().nth(out[k]).expect("node index");
            out.extend(node.children().map(|c| c.index()));
            k += 1;
        }
        out
    };
    roots
        .into_iter()
        .map(tree)
        .max_by_key(Vec::len)
        .ok_or_else(|| "it has no nodes".to_string())
}

/// One animated property of one joint.
struct Track {
    joint: usize,
    rotation: bool,
    step: bool,
    times: Vec<f32>,
    values: Vec<[f32; 4]>,
}

impl Track {
    fn sample(&self, t: f32) -> [f32; 4] {
        let k = self.times.partition_point(|&x| x <= t);
        if k == 0 {
            return self.values[0];
        }
        if k == self.times.len() || self.step {
            return self.values[k - 1];
        }
        let (t0, t1) = (self.times[k - 1], self.times[k]);
        let u = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        let (a, b) = (self.values[k - 1], self.values[k]);
        if self.rotation {
            Quat::from_array(a)
                .normalize()
                .slerp(Quat::from_array(b).normalize(), u)
                .to_array()
        } else {
            std::array::from_fn(|i| a[i] + (b[i] - a[i]) * u)
        }
    }
}

/// First and last key time and the rate the keys are set at (the median spacing of the longest track,
/// snapped to a whole rate when close); 30 fps for a file without animation.
fn key_rate(tracks: &[Track]) -> (f32, f32, f32) {
    let start = tracks
        .iter()
        .map(|t| t.times[0])
        .fold(f32::INFINITY, f32::min);
    let end = tracks
        .iter()
        .map(|t| *t.times.last().expect("keys"))
        .fold(f32::NEG_INFINITY, f32::max);
    let Some(longest) = tracks
        .iter()
        .max_by_key(|t| t.times.len())
        .filter(|t| t.times.len() > 1)
    else {
        let s = if start.is_finite() { start } else { 0.0 };
        return (s, s, 30.0);
    };
    let mut gaps: Vec<f32> = longest
        .times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|g| *g > 0.0)
        .collect();
    gaps.sort_by(f32::total_cmp);
    let dt = gaps.get(gaps.len() / 2).copied().unwrap_or(1.0 / 30.0);
    let raw = 1.0 / dt;
    let fps = if (raw - raw.round()).abs() < 1e-2 * raw {
        raw.round()
    } else {
        raw
    };
    (start, end, fps.clamp(1.0, 1000.0))
}
