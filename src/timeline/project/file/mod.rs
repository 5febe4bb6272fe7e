//! The project file's JSON shapes (DESIGN.md's contract) and the conversions between them and the
//! document, with every check a hand-edited or hostile file needs.

use super::*;
use crate::timeline::MAX_BLEND;

mod read;
pub(super) use read::from_file;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct FileSampler {
    steps: i64,
    w_content: f32,
    w_style: f32,
    /// Absent in projects written before the foot-contact cleanup existed: on, as for new projects.
    #[serde(default = "yes")]
    foot_lock: bool,
    /// Absent in projects written before the manner term existed: its default.
    #[serde(default = "default_manner_weight")]
    manner_weight: f32,
}

fn default_manner_weight() -> f32 {
    crate::inference::settings::DEFAULT_MANNER_WEIGHT
}

pub(super) fn yes() -> bool {
    true
}

impl Default for FileSampler {
    fn default() -> Self {
        let d = SamplerSettings::default();
        FileSampler {
            steps: d.steps.into(),
            w_content: d.w_content,
            w_style: d.w_style,
            foot_lock: d.foot_lock,
            manner_weight: d.manner_weight,
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct FileText {
    start: i64,
    end: i64,
    prompt: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    id: Option<u64>,
    /// Cross-fade from the clip before, in frames (0 = a hard switch).
    #[serde(default, skip_serializing_if = "is_zero")]
    blend: u32,
}

pub(super) fn is_zero(v: &u32) -> bool {
    *v == 0
}

pub(super) fn is_one(s: &f32) -> bool {
    *s == 1.0
}
pub(super) fn one() -> f32 {
    1.0
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct FileStyle {
    start: i64,
    end: i64,
    clip: String,
    #[serde(default = "one", skip_serializing_if = "is_one")]
    strength: f32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    id: Option<u64>,
    #[serde(default, skip_serializing_if = "is_zero")]
    blend: u32,
}

/// Part lanes by name; unknown names are rejected by serde with the expected ones listed.
#[derive(Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct FileParts {
    #[serde(default)]
    left_arm: Vec<FileStyle>,
    #[serde(default)]
    right_arm: Vec<FileStyle>,
    #[serde(default)]
    spine: Vec<FileStyle>,
    #[serde(default)]
    legs: Vec<FileStyle>,
    #[serde(default)]
    root: Vec<FileStyle>,
}

impl FileParts {
    fn get_mut(&mut self, p: BodyPart) -> &mut Vec<FileStyle> {
        match p {
            BodyPart::Legs => &mut self.legs,
            BodyPart::Spine => &mut self.spine,
            BodyPart::LeftArm => &mut self.left_arm,
            BodyPart::RightArm => &mut self.right_arm,
            BodyPart::Root => &mut self.root,
        }
    }
}

#[derive(Serialize, Deserialize, Default, PartialEq)]
#[serde(deny_unknown_fields)]
pub(super) struct FileFlags {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    muted: bool,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    solo: bool,
}

/// Flags of the lanes that the contract lists (text = the first text track).
#[derive(Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct FileLanes {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    text: Option<FileFlags>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    style: Option<FileFlags>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    left_arm: Option<FileFlags>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    right_arm: Option<FileFlags>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    spine: Option<FileFlags>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    legs: Option<FileFlags>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    root: Option<FileFlags>,
}

impl FileLanes {
    fn part(&mut self, p: BodyPart) -> &mut Option<FileFlags> {
        match p {
            BodyPart::Legs => &mut self.legs,
            BodyPart::Spine => &mut self.spine,
            BodyPart::LeftArm => &mut self.left_arm,
            BodyPart::RightArm => &mut self.right_arm,
            BodyPart::Root => &mut self.root,
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct FileTextTrack {
    #[serde(default)]
    name: String,
    #[serde(default)]
    muted: bool,
    #[serde(default)]
    solo: bool,
    #[serde(default)]
    clips: Vec<FileText>,
}

/// Where a recovery file came from, so it resolves references like the project did.
#[derive(Serialize, Deserialize, Clone)]
pub(super) struct FileRecovery {
    #[serde(default)]
    pub(super) project: Option<PathBuf>,
    #[serde(default)]
    pub(super) project_dir: Option<PathBuf>,
}

pub(super) fn is_empty_lanes(l: &FileLanes) -> bool {
    [
        &l.text,
        &l.style,
        &l.left_arm,
        &l.right_arm,
        &l.spine,
        &l.legs,
        &l.root,
    ]
    .iter()
    .all(|f| f.is_none())
}

/// Unknown fields are refused (as in every nested object): a misspelt field silently ignored would
/// lose what the user meant, and a newer version's field cannot be kept on the next save.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct FileMarker {
    frame: i64,
    name: String,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct FileProject {
    version: i64,
    frames: i64,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    sampler: FileSampler,
    #[serde(default)]
    text: Vec<FileText>,
    #[serde(default)]
    style: Vec<FileStyle>,
    #[serde(default)]
    parts: FileParts,
    // Optional extensions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fps: Option<i64>,
    #[serde(default, rename = "loop", skip_serializing_if = "Option::is_none")]
    loop_region: Option<[i64; 2]>,
    /// Locked frame ranges of the take, `[start, end)` each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    locks: Vec<[i64; 2]>,
    /// Named frames on the ruler, in frame order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    markers: Vec<FileMarker>,
    /// Text tracks after the first (which is `text`), top to bottom.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    extra_text_tracks: Vec<FileTextTrack>,
    #[serde(default, skip_serializing_if = "is_empty_lanes")]
    lanes: FileLanes,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    next_id: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) recovery: Option<FileRecovery>,
}

/// How references are written: relative to a target directory, or exactly as in the document.
pub(super) enum Refs<'a> {
    RelativeTo(&'a Path),
    Verbatim,
}

pub(super) fn path_to_string(p: &Path) -> String {
    if p.is_relative() {
        p.components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join("/")
    } else {
        p.to_string_lossy().into_owned()
    }
}

pub(super) fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

pub(super) fn to_file(tl: &Timeline, refs: Refs<'_>) -> FileProject {
    let write_ref = |r: &Path| -> String {
        match refs {
            Refs::Verbatim => path_to_string(r),
            Refs::RelativeTo(dir) => {
                let abs = absolute(&tl.resolve_reference(r));
                let rel = path_to_string(&relative_to(&abs, dir).unwrap_or(abs));
                // A reference to the project's own folder (or a folder named by spaces in it)
                // is blank relative to it, which reads back as "clip path is empty" and made the
                // saved project unreadable (found by fuzzing): prefix "./".
                if rel.trim().is_empty() {
                    format!("./{rel}")
                } else {
                    rel
                }
            }
        }
    };
    let text = |c: &TextClip| FileText {
        start: c.start.into(),
        end: c.end.into(),
        prompt: c.prompt.clone(),
        id: Some(c.id.0),
        blend: c.blend_in,
    };
    let style = |t: &StyleTrack| -> Vec<FileStyle> {
        t.clips
            .iter()
            .map(|c| FileStyle {
                start: c.start.into(),
                end: c.end.into(),
                clip: write_ref(&c.reference),
                strength: c.strength,
                id: Some(c.id.0),
                blend: c.blend_in,
            })
            .collect()
    };
    let flags = |name: Option<&str>, default_name: &str, muted: bool, solo: bool| {
        let f = FileFlags {
            name: name.filter(|n| *n != default_name).map(str::to_owned),
            muted,
            solo,
        };
        (f != FileFlags::default()).then_some(f)
    };
    let first = &tl.text_tracks[0];
    let mut parts = FileParts::default();
    let mut lanes = FileLanes {
        text: flags(Some(&first.name), "Text", first.muted, first.solo),
        style: flags(None, "", tl.style.muted, tl.style.solo),
        ..FileLanes::default()
    };
    for p in BodyPart::ALL {
        let t = &tl.parts[p];
        *parts.get_mut(p) = style(t);
        *lanes.part(p) = flags(None, "", t.muted, t.solo);
    }
    FileProject {
        version: VERSION,
        frames: tl.frames.into(),
        seed: tl.sampler.seed,
        sampler: FileSampler {
            steps: tl.sampler.steps.into(),
            w_content: tl.sampler.w_content,
            w_style: tl.sampler.w_style,
            foot_lock: tl.sampler.foot_lock,
            manner_weight: tl.sampler.manner_weight,
        },
        text: first.clips.iter().map(text).collect(),
        style: style(&tl.style),
        parts,
        fps: Some(tl.fps.into()),
        loop_region: tl.loop_region.map(|(s, e)| [s.into(), e.into()]),
        locks: tl
            .locks
            .iter()
            .map(|&(s, e)| [s.into(), e.into()])
            .collect(),
        markers: tl
            .markers
            .iter()
            .map(|m| FileMarker {
                frame: m.frame.into(),
                name: m.name.clone(),
            })
            .collect(),
        extra_text_tracks: tl.text_tracks[1..]
            .iter()
            .map(|t| FileTextTrack {
                name: t.name.clone(),
                muted: t.muted,
                solo: t.solo,
                clips: t.clips.iter().map(text).collect(),
            })
            .collect(),
        lanes,
        next_id: Some(tl.next_id),
        recovery: None,
    }
}
