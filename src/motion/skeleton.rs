//! A joint hierarchy: names, parents and rest offsets.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// One joint of a hierarchy. `offset` is the rest translation from the parent, in the parent's frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    pub name: String,
    pub parent: Option<usize>,
    pub offset: Vec3,
    /// The BVH `End Site` offset, kept so exports and bone drawing have a tip for leaf joints.
    pub end_site: Option<Vec3>,
}

/// Joints in topological order: a parent always comes before its children, joint 0 is the root.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Skeleton {
    pub joints: Vec<Joint>,
}

impl Skeleton {
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    pub fn parent(&self, j: usize) -> Option<usize> {
        self.joints[j].parent
    }

    pub fn children(&self, j: usize) -> impl Iterator<Item = usize> + '_ {
        self.joints
            .iter()
            .enumerate()
            .filter(move |(_, c)| c.parent == Some(j))
            .map(|(i, _)| i)
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.joints.iter().map(|j| j.name.as_str())
    }

    /// True when every parent index points backwards (what FK relies on).
    pub fn is_topologically_ordered(&self) -> bool {
        self.joints.iter().enumerate().all(|(i, j)| match j.parent {
            None => i == 0,
            Some(p) => p < i,
        })
    }

    /// Rest-pose world positions (all local rotations identity).
    pub fn rest_positions(&self) -> Vec<Vec3> {
        let mut out: Vec<Vec3> = Vec::with_capacity(self.len());
        for j in &self.joints {
            let p = match j.parent {
                Some(p) => out[p] + j.offset,
                None => j.offset,
            };
            out.push(p);
        }
        out
    }
}
