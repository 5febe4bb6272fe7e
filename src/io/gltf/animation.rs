//! The animation of a glTF export: one LINEAR sampler per joint rotation (and per moving
//! translation), keyed once per frame, targeting the joint nodes; used by the plain export and by
//! the copy of a character's file.

use super::{Builder, ExportError, CM_TO_M, STATIC_TRANSLATION_EPS_CM};
use crate::motion::Motion;
use glam::Quat;
use gltf_json as json;
use json::accessor::ComponentType;
use json::validation::Checked::Valid;
use json::Index;

/// The animation's samplers and channels while they are added; every sampler shares one time input.
struct AnimationBuilder {
    time_acc: Index<json::Accessor>,
    frames: usize,
    samplers: Vec<json::animation::Sampler>,
    channels: Vec<json::animation::Channel>,
}

impl AnimationBuilder {
    /// One LINEAR sampler over `bytes` (one value per frame) and the channel that drives `path` of
    /// node `node` with it.
    fn channel(
        &mut self,
        b: &mut Builder,
        node: usize,
        bytes: Vec<u8>,
        type_: json::accessor::Type,
        path: json::animation::Property,
    ) {
        let out = b.accessor(
            &bytes,
            None,
            self.frames,
            ComponentType::F32,
            type_,
            None,
            None,
        );
        let s = Index::new(self.samplers.len() as u32);
        self.samplers.push(json::animation::Sampler {
            extensions: None,
            extras: Default::default(),
            input: self.time_acc,
            interpolation: Valid(json::animation::Interpolation::Linear),
            output: out,
        });
        self.channels.push(json::animation::Channel {
            sampler: s,
            target: json::animation::Target {
                extensions: None,
                extras: Default::default(),
                node: Index::new(node as u32),
                path: Valid(path),
            },
            extensions: None,
            extras: Default::default(),
        });
    }
}

/// Joint `j`'s rotation keys, normalized and sign-continuous so LINEAR slerp takes the short way
/// between keys.
fn rotation_keys(motion: &Motion, j: usize) -> Vec<f32> {
    let frames = motion.num_frames();
    let mut prev = Quat::IDENTITY;
    let mut rot = Vec::with_capacity(frames * 4);
    for f in 0..frames {
        let mut q = motion.rotations(f)[j].normalize();
        if f > 0 && q.dot(prev) < 0.0 {
            q = -q;
        }
        prev = q;
        rot.extend(q.to_array());
    }
    rot
}

/// Whether joint `j`'s translation ever leaves its rest offset (else it gets no channel).
fn translation_moves(motion: &Motion, j: usize) -> bool {
    let offset = motion.skeleton.joints[j].offset;
    (0..motion.num_frames()).any(|f| {
        (motion.translations(f)[j] - offset).abs().max_element() > STATIC_TRANSLATION_EPS_CM
    })
}

/// The one animation: keyframe k = frame k, a rotation channel per joint (on node `nodes[j]`),
/// translation channels for the root and for every joint whose translation moves.
pub(in crate::io) fn push_animation(
    b: &mut Builder,
    motion: &Motion,
    nodes: &[usize],
) -> Result<(), ExportError> {
    use json::accessor::Type as T;
    let frames = motion.num_frames();
    let times: Vec<f32> = (0..frames).map(|f| f as f32 / motion.fps).collect();
    if times.windows(2).any(|w| w[1] <= w[0]) {
        return Err(ExportError("too many frames for f32 key times".into()));
    }
    let time_acc = b.accessor(
        &crate::io::f32s_to_le(times.iter().copied()),
        None,
        frames,
        ComponentType::F32,
        T::Scalar,
        Some((vec![times[0]], vec![times[frames - 1]])),
        Some("time".into()),
    );
    let mut anim = AnimationBuilder {
        time_acc,
        frames,
        samplers: Vec::new(),
        channels: Vec::new(),
    };
    for (j, joint) in motion.skeleton.joints.iter().enumerate() {
        let rot = rotation_keys(motion, j);
        anim.channel(
            b,
            nodes[j],
            crate::io::f32s_to_le(rot),
            T::Vec4,
            json::animation::Property::Rotation,
        );
        if joint.parent.is_none() || translation_moves(motion, j) {
            let tr = (0..frames).flat_map(|f| (motion.translations(f)[j] * CM_TO_M).to_array());
            anim.channel(
                b,
                nodes[j],
                crate::io::f32s_to_le(tr),
                T::Vec3,
                json::animation::Property::Translation,
            );
        }
    }
    b.root.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        channels: anim.channels,
        name: Some("Take".into()),
        samplers: anim.samplers,
    });
    Ok(())
}
