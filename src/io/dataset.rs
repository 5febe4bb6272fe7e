//! Bandai Namco Research Motion dataset 2: listing clips with their labels and split, and loading them
//! onto the model skeleton. The archive is unpacked once into a git-ignored folder (`data/` by default).

use super::{bvh, IoError};
use crate::motion::{model, Motion, Skeleton};
use std::path::{Path, PathBuf};

/// Content labels in the data set's own order (`cfg/content_label.txt`).
pub const CONTENTS: [&str; 10] = [
    "walk",
    "walk-turn-left",
    "walk-turn-right",
    "run",
    "wave-both-hands",
    "wave-left-hand",
    "wave-right-hand",
    "raise-up-both-hands",
    "raise-up-left-hand",
    "raise-up-right-hand",
];

/// Style labels in the data set's own order (`cfg/style_label.txt`).
pub const STYLES: [&str; 7] = [
    "active",
    "elderly",
    "exhausted",
    "feminine",
    "masculine",
    "normal",
    "youthful",
];

/// Content × style pairs held out whole (DESIGN.md, Evaluation protocol).
pub const HELD_OUT_PAIRS: [(&str, &str); 10] = [
    ("walk", "elderly"),
    ("run", "feminine"),
    ("wave-both-hands", "exhausted"),
    ("raise-up-both-hands", "youthful"),
    ("walk-turn-left", "masculine"),
    ("walk-turn-right", "masculine"),
    ("wave-left-hand", "active"),
    ("wave-right-hand", "active"),
    ("raise-up-left-hand", "normal"),
    ("raise-up-right-hand", "normal"),
];

/// The content a mirror image performs: left and right swap.
pub fn mirrored_content(content: usize) -> usize {
    let name = CONTENTS[content];
    let swapped = if name.contains("left") {
        name.replace("left", "right")
    } else {
        name.replace("right", "left")
    };
    CONTENTS
        .iter()
        .position(|c| *c == swapped)
        .unwrap_or(content)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Split {
    Train,
    /// Take number divisible by 10.
    HeldOutTake,
    /// One of the ten held-out content × style pairs.
    HeldOutPair,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClipInfo {
    pub path: PathBuf,
    pub content: usize,
    pub style: usize,
    pub take: u32,
}

impl ClipInfo {
    pub fn content_name(&self) -> &'static str {
        CONTENTS[self.content]
    }

    pub fn style_name(&self) -> &'static str {
        STYLES[self.style]
    }

    pub fn split(&self) -> Split {
        let pair = (self.content_name(), self.style_name());
        if HELD_OUT_PAIRS.contains(&pair) {
            Split::HeldOutPair
        } else if self.take.is_multiple_of(10) {
            Split::HeldOutTake
        } else {
            Split::Train
        }
    }

    /// Parse `dataset-2_{content}_{style}_{take}.bvh`.
    pub fn from_path(path: &Path) -> Option<ClipInfo> {
        let stem = path.file_stem()?.to_str()?;
        let rest = stem.strip_prefix("dataset-2_")?;
        let (rest, take) = rest.rsplit_once('_')?;
        let (content, style) = rest.rsplit_once('_')?;
        Some(ClipInfo {
            path: path.to_path_buf(),
            content: CONTENTS.iter().position(|c| *c == content)?,
            style: STYLES.iter().position(|s| *s == style)?,
            take: take.parse().ok()?,
        })
    }
}

/// The folder holding the `.bvh` files: `dir` itself, `dir/data`, or the unpacked archive inside `dir`.
pub fn find_clip_dir(dir: &Path) -> Result<PathBuf, IoError> {
    let candidates = [
        dir.to_path_buf(),
        dir.join("data"),
        dir.join("Bandai-Namco-Research-Motiondataset-2")
            .join("data"),
    ];
    for c in candidates {
        let has_bvh = std::fs::read_dir(&c)
            .map(|rd| {
                rd.flatten()
                    .any(|e| e.path().extension().is_some_and(|x| x == "bvh"))
            })
            .unwrap_or(false);
        if has_bvh {
            return Ok(c);
        }
    }
    Err(IoError::invalid(
        dir,
        "no dataset-2 BVH files here (unpack ../shared/data/bandai-ds2.tar.xz with `tar -xJf` into this folder)",
    ))
}

/// Every clip of the data set, sorted by file name.
pub fn list_clips(dir: &Path) -> Result<Vec<ClipInfo>, IoError> {
    let clip_dir = find_clip_dir(dir)?;
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&clip_dir).map_err(|e| IoError::io(&clip_dir, e))? {
        let path = entry.map_err(|e| IoError::io(&clip_dir, e))?.path();
        if path.extension().is_some_and(|x| x == "bvh") {
            match ClipInfo::from_path(&path) {
                Some(info) => out.push(info),
                None => {
                    return Err(IoError::invalid(
                        &path,
                        "file name is not dataset-2_{content}_{style}_{take}.bvh",
                    ))
                }
            }
        }
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    Ok(out)
}

/// Read a data set clip onto the model skeleton: the static `joint_Root` is folded into `Hips` and the
/// constant position channels of the other joints are replaced by the model's offsets.
pub fn load_clip(path: &Path) -> Result<Motion, IoError> {
    let clip = bvh::read_file(path)?;
    from_dataset_skeleton(path, &clip.motion)
}

pub fn from_dataset_skeleton(path: &Path, m: &Motion) -> Result<Motion, IoError> {
    let src: &Skeleton = &m.skeleton;
    let hips = src
        .index_of("Hips")
        .ok_or_else(|| IoError::invalid(path, "no Hips joint"))?;
    let map: Vec<usize> = model::joint_names()
        .map(|n| src.index_of(n))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| {
            IoError::invalid(
                path,
                "not the dataset-2 skeleton (model joint names missing)",
            )
        })?;
    let model_sk = model::skeleton();
    for (j, &s) in map.iter().enumerate() {
        let expected = model_sk.joints[j].parent.map(|p| map[p]);
        if j != model::HIPS && src.joints[s].parent != expected {
            return Err(IoError::invalid(
                path,
                format!(
                    "joint {} has another parent than in the model skeleton",
                    src.joints[s].name
                ),
            ));
        }
    }
    let frames = m.num_frames();
    let mut out = Motion::rest(model_sk, m.fps, frames);
    let parents = m.parents();
    for f in 0..frames {
        // World transform of the Hips' parent chain (joint_Root and anything else above it).
        let (mut r, mut t) = (glam::Quat::IDENTITY, glam::Vec3::ZERO);
        let mut chain = Vec::new();
        let mut p = parents[hips];
        while let Some(i) = p {
            chain.push(i);
            p = parents[i];
        }
        for &i in chain.iter().rev() {
            t += r * m.translations(f)[i];
            r = (r * m.rotations(f)[i]).normalize();
        }
        let rots = m.rotations(f);
        let hips_t = m.translations(f)[hips];
        let dst = out.rotations_mut(f);
        for (j, &s) in map.iter().enumerate() {
            dst[j] = rots[s];
        }
        dst[model::HIPS] = (r * rots[hips]).normalize();
        out.translations_mut(f)[model::HIPS] = t + r * hips_t;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names_and_splits() {
        let i =
            ClipInfo::from_path(Path::new("x/dataset-2_walk-turn-left_masculine_020.bvh")).unwrap();
        assert_eq!(
            (i.content_name(), i.style_name(), i.take),
            ("walk-turn-left", "masculine", 20)
        );
        assert_eq!(i.split(), Split::HeldOutPair);
        let i =
            ClipInfo::from_path(Path::new("dataset-2_raise-up-right-hand_active_030.bvh")).unwrap();
        assert_eq!(i.split(), Split::HeldOutTake);
        let i =
            ClipInfo::from_path(Path::new("dataset-2_raise-up-right-hand_active_031.bvh")).unwrap();
        assert_eq!(i.split(), Split::Train);
        assert!(ClipInfo::from_path(Path::new("dataset-2_fly_active_001.bvh")).is_none());
    }

    #[test]
    fn mirror_contents() {
        let idx = |n| CONTENTS.iter().position(|c| *c == n).unwrap();
        assert_eq!(
            mirrored_content(idx("wave-left-hand")),
            idx("wave-right-hand")
        );
        assert_eq!(
            mirrored_content(idx("walk-turn-right")),
            idx("walk-turn-left")
        );
        assert_eq!(mirrored_content(idx("run")), idx("run"));
    }
}
