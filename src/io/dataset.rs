//! Bandai Namco Research Motion datasets 2 and 1 (nine of dataset 1's styles): listing clips with their
//! labels and split, and loading them onto the model skeleton. Both share one skeleton. The archives are
//! unpacked once into a git-ignored folder (`data/` by default).
//!
//! Labels are one list per kind, dataset 2's first in its own order, so that a judge trained on dataset 2
//! alone (7 styles, 10 contents) reads the same indices. Dataset 1's labels are taken as its file names
//! say: a name both data sets use (active, feminine, normal; walk, run) is one label, and near-synonyms
//! (old and elderly, tired and exhausted, masculinity and masculine) stay apart.

use super::{bvh, IoError};
use crate::motion::{rig, Motion, Skeleton};
use std::path::{Path, PathBuf};

/// Content labels: dataset 2's ten in its own order (`cfg/content_label.txt`), then dataset 1's others.
pub const CONTENTS: [&str; 25] = [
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
    "walk-back",
    "walk-left",
    "walk-right",
    "dash",
    "bow",
    "bye",
    "byebye",
    "guide",
    "call",
    "respond",
    "punch",
    "kick",
    "slash",
    "dance-short",
    "dance-long",
];

/// Style labels: dataset 2's seven in its own order (`cfg/style_label.txt`), then dataset 1's others.
pub const STYLES: [&str; 13] = [
    "active",
    "elderly",
    "exhausted",
    "feminine",
    "masculine",
    "normal",
    "youthful",
    "angry",
    "masculinity",
    "musical",
    "not-confident",
    "old",
    "tired",
];

/// How many of [`CONTENTS`] and [`STYLES`] dataset 2 has: the first ones.
pub const DS2_CONTENTS: usize = 10;
pub const DS2_STYLES: usize = 7;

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

/// Dataset 1's content × style pairs held out whole. Each pairs one of its new actions with one of its
/// new manners, so the evaluation can judge combinations the generator never saw; none is sided, so
/// mirror images stay in the same split.
pub const HELD_OUT_PAIRS_DS1: [(&str, &str); 5] = [
    ("dash", "angry"),
    ("bow", "old"),
    ("guide", "musical"),
    ("walk-back", "not-confident"),
    ("byebye", "tired"),
];

/// Dataset 1 has one take per content × style, two for walk: walk's second take is held out (nine
/// walks, one per manner, that the generator never trains on: the manner-retrieval references).
pub const DS1_HELD_OUT_TAKE: (&str, u32) = ("walk", 2);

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
    /// A training clip of a style withheld from every generator stage (`data build --withhold-styles`):
    /// the held-out-styles variant of the evaluation. Judges still learn it.
    WithheldStyle,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClipInfo {
    pub path: PathBuf,
    /// Which Bandai Namco data set: 1 or 2.
    #[serde(default = "dataset_two")]
    pub dataset: u8,
    pub content: usize,
    pub style: usize,
    pub take: u32,
}

fn dataset_two() -> u8 {
    2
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
        if self.dataset == 1 {
            return if HELD_OUT_PAIRS_DS1.contains(&pair) {
                Split::HeldOutPair
            } else if (pair.0, self.take) == DS1_HELD_OUT_TAKE {
                Split::HeldOutTake
            } else {
                Split::Train
            };
        }
        if HELD_OUT_PAIRS.contains(&pair) {
            Split::HeldOutPair
        } else if self.take.is_multiple_of(10) {
            Split::HeldOutTake
        } else {
            Split::Train
        }
    }

    /// Parse `dataset-{1,2}_{content}_{style}_{take}.bvh`.
    pub fn from_path(path: &Path) -> Option<ClipInfo> {
        let stem = path.file_stem()?.to_str()?;
        let (dataset, rest) = if let Some(r) = stem.strip_prefix("dataset-2_") {
            (2, r)
        } else {
            (1, stem.strip_prefix("dataset-1_")?)
        };
        let (rest, take) = rest.rsplit_once('_')?;
        let (content, style) = rest.rsplit_once('_')?;
        Some(ClipInfo {
            path: path.to_path_buf(),
            dataset,
            content: CONTENTS.iter().position(|c| *c == content)?,
            style: STYLES.iter().position(|s| *s == style)?,
            take: take.parse().ok()?,
        })
    }
}

/// The folders holding the `.bvh` files: `dir` itself, `dir/data`, and the unpacked archives of either
/// data set inside `dir` (both when both are there).
pub fn find_clip_dirs(dir: &Path) -> Result<Vec<PathBuf>, IoError> {
    let candidates = [
        dir.to_path_buf(),
        dir.join("data"),
        dir.join("Bandai-Namco-Research-Motiondataset-2")
            .join("data"),
        dir.join("Bandai-Namco-Research-Motiondataset-1")
            .join("data"),
    ];
    let mut found: Vec<PathBuf> = Vec::new();
    for c in candidates {
        let has_bvh = std::fs::read_dir(&c)
            .map(|rd| {
                rd.flatten()
                    .any(|e| e.path().extension().is_some_and(|x| x == "bvh"))
            })
            .unwrap_or(false);
        let canon = c.canonicalize().unwrap_or_else(|_| c.clone());
        if has_bvh && !found.contains(&canon) {
            found.push(canon);
        }
    }
    if found.is_empty() {
        return Err(IoError::invalid(
            dir,
            "no dataset BVH files here (unpack ../shared/data/bandai-ds2.tar.xz, and optionally \
             bandai-ds1-nine-styles.tar.xz, with `tar -xJf` into this folder)",
        ));
    }
    Ok(found)
}

/// Every clip of the data sets under `dir`, sorted by file name (dataset 1's first).
pub fn list_clips(dir: &Path) -> Result<Vec<ClipInfo>, IoError> {
    let mut out = Vec::new();
    for clip_dir in find_clip_dirs(dir)? {
        list_dir(&clip_dir, &mut out)?;
    }
    out.sort_by(|a, b| a.path.file_name().cmp(&b.path.file_name()));
    out.dedup_by(|a, b| a.path.file_name() == b.path.file_name());
    Ok(out)
}

fn list_dir(clip_dir: &Path, out: &mut Vec<ClipInfo>) -> Result<(), IoError> {
    for entry in std::fs::read_dir(clip_dir).map_err(|e| IoError::io(clip_dir, e))? {
        let path = entry.map_err(|e| IoError::io(clip_dir, e))?.path();
        if path.extension().is_some_and(|x| x == "bvh") {
            match ClipInfo::from_path(&path) {
                Some(info) => out.push(info),
                None => return Err(IoError::invalid(
                    &path,
                    "file name is not dataset-{1,2}_{content}_{style}_{take}.bvh with known labels",
                )),
            }
        }
    }
    Ok(())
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
    let map: Vec<usize> = rig::joint_names()
        .map(|n| src.index_of(n))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| {
            IoError::invalid(
                path,
                "not the dataset-2 skeleton (model joint names missing)",
            )
        })?;
    let model_sk = rig::skeleton();
    for (j, &s) in map.iter().enumerate() {
        let expected = model_sk.joints[j].parent.map(|p| map[p]);
        if j != rig::HIPS && src.joints[s].parent != expected {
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
        dst[rig::HIPS] = (r * rots[hips]).normalize();
        out.translations_mut(f)[rig::HIPS] = t + r * hips_t;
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
    fn dataset_one_labels_and_splits() {
        let i =
            ClipInfo::from_path(Path::new("dataset-1_walk-back_not-confident_001.bvh")).unwrap();
        assert_eq!(
            (i.dataset, i.content_name(), i.style_name()),
            (1, "walk-back", "not-confident")
        );
        assert_eq!(i.split(), Split::HeldOutPair);
        let i = ClipInfo::from_path(Path::new("dataset-1_walk_old_002.bvh")).unwrap();
        assert_eq!((i.style_name(), i.split()), ("old", Split::HeldOutTake));
        let i = ClipInfo::from_path(Path::new("dataset-1_walk_old_001.bvh")).unwrap();
        assert_eq!(i.split(), Split::Train);
        // Shared names are one label; near-synonyms are not merged.
        let a = ClipInfo::from_path(Path::new("dataset-1_run_active_001.bvh")).unwrap();
        let b = ClipInfo::from_path(Path::new("dataset-2_run_active_010.bvh")).unwrap();
        assert_eq!((a.style, a.content), (b.style, b.content));
        assert!(STYLES.contains(&"old") && STYLES.contains(&"elderly"));
        assert!(CONTENTS[..DS2_CONTENTS].iter().all(|c| !c.contains("back")));
        assert_eq!(STYLES[DS2_STYLES - 1], "youthful");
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
        assert_eq!(mirrored_content(idx("walk-left")), idx("walk-right"));
        assert_eq!(mirrored_content(idx("walk-back")), idx("walk-back"));
    }
}
