//! The project file's JSON shapes (DESIGN.md's contract) and the conversions between them and the
//! document, with every check a hand-edited or hostile file needs.

use super::*;
use crate::timeline::MAX_BLEND;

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

/// Check one clip interval of the file; `what` names it like `parts.left_arm[0]`.
pub(super) fn interval(what: &str, s: i64, e: i64, frames: u32) -> Result<(u32, u32), String> {
    if s < 0 {
        return Err(format!("{what}: start {s} is negative"));
    }
    if e <= s {
        return Err(format!("{what}: end {e} is not after start {s}"));
    }
    if e > i64::from(frames) {
        return Err(format!("{what}: end {e} is beyond frames {frames}"));
    }
    if e - s < i64::from(MIN_CLIP_FRAMES) {
        return Err(format!(
            "{what}: [{s}, {e}) is shorter than the minimum of {MIN_CLIP_FRAMES} frames"
        ));
    }
    Ok((s as u32, e as u32))
}

/// Sort a lane and reject overlaps, naming both intervals.
pub(super) fn sorted_lane<C>(
    what: &str,
    mut clips: Vec<C>,
    span: impl Fn(&C) -> (u32, u32),
) -> Result<Vec<C>, String> {
    clips.sort_by_key(|c| span(c));
    for w in clips.windows(2) {
        let ((a, b), (c, d)) = (span(&w[0]), span(&w[1]));
        if b > c {
            return Err(format!("{what}: clips [{a}, {b}) and [{c}, {d}) overlap"));
        }
    }
    Ok(clips)
}

/// Clip ids from the file must be unique and non-zero.
#[derive(Default)]
pub(super) struct IdCheck {
    used: std::collections::HashSet<u64>,
}

impl IdCheck {
    fn check(&mut self, what: &str, id: Option<u64>) -> Result<Option<u64>, String> {
        if let Some(id) = id {
            if id == 0 || !self.used.insert(id) {
                return Err(format!("{what}: clip id {id} is zero or used twice"));
            }
        }
        Ok(id)
    }
}

/// A lane's clips as read, with the file's id (if any) beside each; ids are assigned afterwards.
pub(super) type ReadClips<C> = Vec<(Option<u64>, C)>;

/// Version, fps, length and sampler of a file: the length in frames and the sampler settings.
pub(super) fn read_header(f: &FileProject) -> Result<(u32, SamplerSettings), String> {
    if f.version != VERSION {
        return Err(format!(
            "unsupported version {} (this build reads version {VERSION})",
            f.version
        ));
    }
    if let Some(fps) = f.fps {
        if fps != i64::from(FPS) {
            return Err(format!("fps {fps} not supported: frames are at {FPS} fps"));
        }
    }
    if f.frames < i64::from(MIN_CLIP_FRAMES) || f.frames > i64::from(MAX_FRAMES) {
        return Err(format!(
            "frames {} outside {MIN_CLIP_FRAMES}..={MAX_FRAMES}",
            f.frames
        ));
    }
    let sampler = SamplerSettings {
        // Out of u32's range is out of 1..=MAX_STEPS too: validate names the value.
        steps: u32::try_from(f.sampler.steps).unwrap_or(u32::MAX),
        w_content: f.sampler.w_content,
        w_style: f.sampler.w_style,
        seed: f.seed,
        foot_lock: f.sampler.foot_lock,
        manner_weight: f.sampler.manner_weight,
    };
    sampler.validate().map_err(|e| format!("sampler.{e}"))?;
    Ok((f.frames as u32, sampler))
}

pub(super) fn read_text_clips(
    what: &str,
    v: Vec<FileText>,
    frames: u32,
    ids: &mut IdCheck,
) -> Result<ReadClips<TextClip>, String> {
    let mut out = Vec::new();
    for (i, c) in v.into_iter().enumerate() {
        let w = format!("{what}[{i}]");
        let (s, e) = interval(&w, c.start, c.end, frames)?;
        out.push((
            ids.check(&w, c.id)?,
            TextClip {
                id: ClipId(0),
                start: s,
                end: e,
                prompt: c.prompt,
                blend_in: c.blend.min(MAX_BLEND),
            },
        ));
    }
    sorted_lane(what, out, |(_, c)| (c.start, c.end))
}

pub(super) fn read_style_clips(
    what: &str,
    v: Vec<FileStyle>,
    frames: u32,
    ids: &mut IdCheck,
) -> Result<ReadClips<StyleClip>, String> {
    let mut out = Vec::new();
    for (i, c) in v.into_iter().enumerate() {
        let w = format!("{what}[{i}]");
        let (s, e) = interval(&w, c.start, c.end, frames)?;
        if c.clip.trim().is_empty() {
            return Err(format!("{w}: clip path is empty"));
        }
        if !(c.strength.is_finite() && (0.0..=MAX_STRENGTH).contains(&c.strength)) {
            return Err(format!(
                "{w}: strength {} outside 0..={MAX_STRENGTH}",
                c.strength
            ));
        }
        out.push((
            ids.check(&w, c.id)?,
            StyleClip {
                id: ClipId(0),
                start: s,
                end: e,
                reference: PathBuf::from(c.clip),
                strength: c.strength,
                blend_in: c.blend.min(MAX_BLEND),
            },
        ));
    }
    sorted_lane(what, out, |(_, c)| (c.start, c.end))
}

/// A style lane as read: mute, solo and its clips.
pub(super) type ReadStyleLane = (bool, bool, ReadClips<StyleClip>);

pub(super) fn from_file(f: FileProject, project_dir: Option<PathBuf>) -> Result<Timeline, String> {
    let (frames, sampler) = read_header(&f)?;
    // Ids: keep the file's (so selections and recovery survive), unique; number the rest afterwards.
    let mut ids = IdCheck::default();

    let mut lanes = f.lanes;
    let flags = |o: Option<FileFlags>| o.unwrap_or_default();
    let first_flags = flags(lanes.text.take());
    let mut text_tracks = vec![(
        first_flags.name.unwrap_or_else(|| "Text".into()),
        first_flags.muted,
        first_flags.solo,
        read_text_clips("text", f.text, frames, &mut ids)?,
    )];
    for (i, t) in f.extra_text_tracks.into_iter().enumerate() {
        let what = format!("extra_text_tracks[{i}].clips");
        text_tracks.push((
            t.name,
            t.muted,
            t.solo,
            read_text_clips(&what, t.clips, frames, &mut ids)?,
        ));
    }
    let style_flags = flags(lanes.style.take());
    let style = (
        style_flags.muted,
        style_flags.solo,
        read_style_clips("style", f.style, frames, &mut ids)?,
    );
    let mut parts_in = f.parts;
    let mut parts = Vec::new();
    for p in BodyPart::ALL {
        let fl = flags(lanes.part(p).take());
        let what = format!("parts.{}", p.name());
        let v = std::mem::take(parts_in.get_mut(p));
        parts.push((
            fl.muted,
            fl.solo,
            read_style_clips(&what, v, frames, &mut ids)?,
        ));
    }

    let mut tl = Timeline::new(frames);
    tl.project_dir = project_dir;
    tl.sampler = sampler;
    let max_id = ids.used.iter().copied().max().unwrap_or(0);
    tl.next_id = f.next_id.unwrap_or(0).max(max_id + 1).max(1);
    fill_lanes(&mut tl, text_tracks, style, parts);
    if let Some([s, e]) = f.loop_region {
        if s < 0 || e <= s || e > i64::from(frames) {
            return Err(format!("loop [{s}, {e}) is not inside [0, {frames})"));
        }
        tl.loop_region = Some((s as u32, e as u32));
    }
    for &[s, e] in &f.locks {
        if s < 0 || e <= s || e > i64::from(frames) {
            return Err(format!(
                "locked range [{s}, {e}) is not inside [0, {frames})"
            ));
        }
        tl.locks.push((s as u32, e as u32));
    }
    for m in &f.markers {
        if m.frame < 0 || m.frame > i64::from(frames) {
            return Err(format!(
                "marker \"{}\" at frame {} is not inside [0, {frames}]",
                m.name, m.frame
            ));
        }
        if tl.markers.iter().any(|n| n.frame as i64 >= m.frame) {
            return Err(format!(
                "marker \"{}\" at frame {}: markers must be in frame order, one per frame",
                m.name, m.frame
            ));
        }
        tl.markers.push(crate::timeline::Marker {
            frame: m.frame as u32,
            name: m
                .name
                .chars()
                .take(crate::timeline::edit::MAX_MARKER_NAME)
                .collect(),
        });
    }
    tl.check()?;
    Ok(tl)
}

/// Puts the lanes as read into `tl`, giving clips without an id a fresh one (in file order).
pub(super) fn fill_lanes(
    tl: &mut Timeline,
    text_tracks: Vec<(String, bool, bool, ReadClips<TextClip>)>,
    style: ReadStyleLane,
    parts: Vec<ReadStyleLane>,
) {
    let assign =
        |id: Option<u64>, tl: &mut Timeline| id.map(ClipId).unwrap_or_else(|| tl.alloc_id());
    tl.text_tracks.clear();
    for (name, muted, solo, clips) in text_tracks {
        let mut t = TextTrack::new(name);
        t.muted = muted;
        t.solo = solo;
        for (id, mut c) in clips {
            c.id = assign(id, tl);
            t.clips.push(c);
        }
        tl.text_tracks.push(t);
    }
    let fill = |(muted, solo, clips): ReadStyleLane, tl: &mut Timeline| -> StyleTrack {
        StyleTrack {
            muted,
            solo,
            clips: clips
                .into_iter()
                .map(|(id, mut c)| {
                    c.id = assign(id, tl);
                    c
                })
                .collect(),
        }
    };
    tl.style = fill(style, tl);
    for (p, lane) in BodyPart::ALL.into_iter().zip(parts) {
        tl.parts[p] = fill(lane, tl);
    }
}
