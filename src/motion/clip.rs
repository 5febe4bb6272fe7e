//! A motion clip: a skeleton plus per-frame local transforms, stored flat (frame-major) because the
//! data set holds hundreds of thousands of frames.

use super::Skeleton;
use glam::{Quat, Vec3};

#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    pub skeleton: Skeleton,
    pub fps: f32,
    /// Local rotation of every joint, `frames × joints`.
    pub rotations: Vec<Quat>,
    /// Local translation of every joint, `frames × joints`; equals the rest offset for joints that have
    /// no position channels. The root's entry is its position in the world.
    pub translations: Vec<Vec3>,
}

impl Motion {
    /// A clip of `frames` rest poses.
    pub fn rest(skeleton: Skeleton, fps: f32, frames: usize) -> Motion {
        let offsets: Vec<Vec3> = skeleton.joints.iter().map(|j| j.offset).collect();
        let n = skeleton.len();
        Motion {
            rotations: vec![Quat::IDENTITY; frames * n],
            translations: offsets.iter().copied().cycle().take(frames * n).collect(),
            skeleton,
            fps,
        }
    }

    pub fn num_joints(&self) -> usize {
        self.skeleton.len()
    }

    pub fn num_frames(&self) -> usize {
        self.rotations
            .len()
            .checked_div(self.num_joints())
            .unwrap_or(0)
    }

    pub fn rotations(&self, frame: usize) -> &[Quat] {
        let n = self.num_joints();
        &self.rotations[frame * n..(frame + 1) * n]
    }

    pub fn rotations_mut(&mut self, frame: usize) -> &mut [Quat] {
        let n = self.num_joints();
        &mut self.rotations[frame * n..(frame + 1) * n]
    }

    pub fn translations(&self, frame: usize) -> &[Vec3] {
        let n = self.num_joints();
        &self.translations[frame * n..(frame + 1) * n]
    }

    pub fn translations_mut(&mut self, frame: usize) -> &mut [Vec3] {
        let n = self.num_joints();
        &mut self.translations[frame * n..(frame + 1) * n]
    }

    pub fn root_position(&self, frame: usize) -> Vec3 {
        self.translations[frame * self.num_joints()]
    }

    pub fn duration_seconds(&self) -> f32 {
        self.num_frames() as f32 / self.fps
    }

    /// Frames `[start, end)` as a new clip.
    pub fn slice(&self, start: usize, end: usize) -> Motion {
        let n = self.num_joints();
        let end = end.min(self.num_frames());
        let start = start.min(end);
        Motion {
            skeleton: self.skeleton.clone(),
            fps: self.fps,
            rotations: self.rotations[start * n..end * n].to_vec(),
            translations: self.translations[start * n..end * n].to_vec(),
        }
    }
}
