//! Forward kinematics: local transforms to world positions and rotations.

use super::Motion;
use glam::{Quat, Vec3};

/// World rotation and position of every joint for one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldPose {
    pub rotations: Vec<Quat>,
    pub positions: Vec<Vec3>,
}

/// FK of one frame given local rotations/translations and parents (parents before children).
pub fn world_pose(parents: &[Option<usize>], rot: &[Quat], trans: &[Vec3], out: &mut WorldPose) {
    out.rotations.clear();
    out.positions.clear();
    for j in 0..parents.len() {
        let (r, p) = match parents[j] {
            Some(p) => {
                let pr = out.rotations[p];
                (pr * rot[j], out.positions[p] + pr * trans[j])
            }
            None => (rot[j], trans[j]),
        };
        out.rotations.push(r.normalize());
        out.positions.push(p);
    }
}

impl Motion {
    pub fn parents(&self) -> Vec<Option<usize>> {
        self.skeleton.joints.iter().map(|j| j.parent).collect()
    }

    pub fn world_pose(&self, frame: usize) -> WorldPose {
        let mut out = WorldPose::default();
        world_pose(
            &self.parents(),
            self.rotations(frame),
            self.translations(frame),
            &mut out,
        );
        out
    }

    /// The world pose of every frame.
    pub fn world_poses(&self) -> Vec<WorldPose> {
        let parents = self.parents();
        (0..self.num_frames())
            .map(|f| {
                let mut pose = WorldPose::default();
                world_pose(&parents, self.rotations(f), self.translations(f), &mut pose);
                pose
            })
            .collect()
    }

    /// World positions of every joint at every frame, `frames × joints`.
    pub fn world_positions(&self) -> Vec<Vec3> {
        let parents = self.parents();
        let mut pose = WorldPose::default();
        let mut out = Vec::with_capacity(self.rotations.len());
        for f in 0..self.num_frames() {
            world_pose(&parents, self.rotations(f), self.translations(f), &mut pose);
            out.extend_from_slice(&pose.positions);
        }
        out
    }
}
