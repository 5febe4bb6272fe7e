//! The document: tracks of clips on integer frames. Fields are private so that every change goes through
//! [`Timeline::apply`], which keeps the invariants (sorted, non-overlapping lanes inside `[0, frames)`).

use crate::inference::SamplerSettings;
use std::path::{Path, PathBuf};

use crate::motion::rig::{BodyPart, PerPart};

use super::paths::relative_to;
use super::{MAX_FRAMES, MIN_CLIP_FRAMES};
use crate::motion::FPS;

/// Stable clip identity: survives moves, resizes, edits of other clips, undo/redo and save/load, so a
/// selection held outside the document keeps pointing at the same clips.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ClipId(pub u64);

impl std::fmt::Display for ClipId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "#{}", self.0)
    }
}

/// One lane of the timeline. Text tracks are layered (index 0 is the top and wins where they overlap);
/// `Style` is the whole-body style track; `Part` lanes override it for one body part.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LaneId {
    Text(usize),
    Style,
    Part(BodyPart),
}

impl LaneId {
    pub fn is_text(self) -> bool {
        matches!(self, LaneId::Text(_))
    }
}

impl std::fmt::Display for LaneId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LaneId::Text(i) => write!(f, "text track {i}"),
            LaneId::Style => write!(f, "style track"),
            LaneId::Part(p) => write!(f, "{} lane", p.name()),
        }
    }
}

/// A prompt in force over `[start, end)`.
#[derive(Clone, Debug, PartialEq)]
pub struct TextClip {
    pub id: ClipId,
    pub start: u32,
    pub end: u32,
    pub prompt: String,
    /// Frames over which the prompt before cross-fades into this one, centred on `start`.
    pub blend_in: u32,
}

/// A style reference clip in force over `[start, end)`. `reference` is kept relative to the project
/// directory (see [`Timeline::project_dir`]) so a project folder can be moved as a whole.
#[derive(Clone, Debug, PartialEq)]
pub struct StyleClip {
    pub id: ClipId,
    pub start: u32,
    pub end: u32,
    pub reference: PathBuf,
    /// Scale of the style code, 0..=[`super::MAX_STRENGTH`]; 1 is the code as encoded.
    pub strength: f32,
    /// Frames over which the style before on the lane cross-fades into this one, centred on
    /// `start`.
    pub blend_in: u32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TextTrack {
    pub name: String,
    pub muted: bool,
    pub solo: bool,
    /// Sorted by start, never overlapping.
    pub clips: Vec<TextClip>,
}

impl TextTrack {
    pub fn new(name: impl Into<String>) -> Self {
        TextTrack {
            name: name.into(),
            muted: false,
            solo: false,
            clips: Vec::new(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Default)]
pub struct StyleTrack {
    pub muted: bool,
    pub solo: bool,
    /// Sorted by start, never overlapping.
    pub clips: Vec<StyleClip>,
}

/// The five body-part lanes, each a style track that overrides the whole-body track for its part.
pub type PartLanes = PerPart<StyleTrack>;

/// A clip seen through its lane, for code that does not care about the clip kind.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ClipRef<'a> {
    Text(&'a TextClip),
    Style(&'a StyleClip),
}

impl ClipRef<'_> {
    /// Frames of cross-fade from the clip before (see [`TextClip::blend_in`]).
    pub fn blend_in(&self) -> u32 {
        match self {
            ClipRef::Text(c) => c.blend_in,
            ClipRef::Style(c) => c.blend_in,
        }
    }

    pub fn id(&self) -> ClipId {
        match self {
            ClipRef::Text(c) => c.id,
            ClipRef::Style(c) => c.id,
        }
    }
    pub fn start(&self) -> u32 {
        match self {
            ClipRef::Text(c) => c.start,
            ClipRef::Style(c) => c.start,
        }
    }
    pub fn end(&self) -> u32 {
        match self {
            ClipRef::Text(c) => c.end,
            ClipRef::Style(c) => c.end,
        }
    }
}

/// Geometry shared by both clip kinds, so lane algorithms are written once.
pub(crate) trait Span: Clone {
    fn id(&self) -> ClipId;
    fn start(&self) -> u32;
    fn end(&self) -> u32;
    fn set(&mut self, start: u32, end: u32);
    fn set_id(&mut self, id: ClipId);
}

macro_rules! impl_span {
    ($t:ty) => {
        impl Span for $t {
            fn id(&self) -> ClipId {
                self.id
            }
            fn start(&self) -> u32 {
                self.start
            }
            fn end(&self) -> u32 {
                self.end
            }
            fn set(&mut self, start: u32, end: u32) {
                self.start = start;
                self.end = end;
            }
            fn set_id(&mut self, id: ClipId) {
                self.id = id;
            }
        }
    };
}
impl_span!(TextClip);
impl_span!(StyleClip);

/// Runs `$body` once per lane with `$clips: &mut Vec<_>` (of the lane's clip type) and `$lane: LaneId`.
/// A macro because the two clip types differ and the body calls generic lane functions.
macro_rules! each_lane_mut {
    ($tl:expr, |$lane:ident, $clips:ident| $body:block) => {{
        for (__i, __t) in $tl.text_tracks.iter_mut().enumerate() {
            #[allow(unused_variables)]
            let $lane = $crate::timeline::LaneId::Text(__i);
            let $clips = &mut __t.clips;
            $body
        }
        {
            #[allow(unused_variables)]
            let $lane = $crate::timeline::LaneId::Style;
            let $clips = &mut $tl.style.clips;
            $body
        }
        for __p in $crate::motion::rig::BodyPart::ALL {
            #[allow(unused_variables)]
            let $lane = $crate::timeline::LaneId::Part(__p);
            let $clips = &mut $tl.parts[__p].clips;
            $body
        }
    }};
}
pub(crate) use each_lane_mut;

/// The timeline document. What is *not* here on purpose: playhead, zoom, selection, snapping (view state,
/// see [`super::TimelineView`]) and history (see [`super::Editor`]), so undo never moves the playhead.
#[derive(Clone, Debug)]
pub struct Timeline {
    pub(crate) frames: u32,
    pub(crate) fps: u32,
    pub(crate) text_tracks: Vec<TextTrack>,
    pub(crate) style: StyleTrack,
    pub(crate) parts: PartLanes,
    pub(crate) loop_region: Option<(u32, u32)>,
    /// Frame ranges `[start, end)` of the take kept exactly when the rest regenerates, sorted and
    /// disjoint. Not a condition of generation: changing them regenerates nothing.
    pub(crate) locks: Vec<(u32, u32)>,
    /// Named frames on the ruler, sorted by frame, one per frame.
    pub(crate) markers: Vec<Marker>,
    pub(crate) sampler: SamplerSettings,
    /// Next id to hand out; only ever grows (also across undo) so an id is never reused for another clip.
    pub(crate) next_id: u64,
    /// Directory that relative style references are relative to; `None` for an unsaved document (then
    /// they are relative to the working directory, which is how the demo finds `assets/`).
    pub(crate) project_dir: Option<PathBuf>,
}

/// A named frame on the ruler (a contact, a beat, a cut): somewhere to jump and snap to. Not a
/// condition of generation.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Marker {
    pub frame: u32,
    pub name: String,
}

/// Equality is content equality: the id allocator and the project location are bookkeeping, not
/// content, so undo "gives the start state exactly" even though ids handed out since stay used.
impl PartialEq for Timeline {
    fn eq(&self, o: &Self) -> bool {
        self.frames == o.frames
            && self.fps == o.fps
            && self.text_tracks == o.text_tracks
            && self.style == o.style
            && self.parts == o.parts
            && self.loop_region == o.loop_region
            && self.locks == o.locks
            && self.markers == o.markers
            && self.sampler == o.sampler
    }
}

impl Timeline {
    /// An empty timeline of `frames` frames (clamped to `MIN_CLIP_FRAMES..=MAX_FRAMES`) with one text track.
    pub fn new(frames: u32) -> Self {
        Timeline {
            frames: frames.clamp(MIN_CLIP_FRAMES, MAX_FRAMES),
            fps: FPS,
            text_tracks: vec![TextTrack::new("Text")],
            style: StyleTrack::default(),
            parts: PartLanes::default(),
            loop_region: None,
            locks: Vec::new(),
            markers: Vec::new(),
            sampler: SamplerSettings::default(),
            next_id: 1,
            project_dir: None,
        }
    }

    /// The demo project the app opens with: two prompts, two whole-body styles, one left-arm lane clip.
    /// References are relative (`assets/styles/<style>.bvh`) and there is no project dir, so they resolve
    /// against the working directory until the app calls [`Timeline::set_project_dir`] with the folder
    /// that holds `assets/`.
    pub fn demo() -> Self {
        use super::Edit;
        let mut t = Timeline::new(400);
        t.sampler.seed = 7;
        let style = |name: &str| PathBuf::from(format!("assets/styles/{name}.bvh"));
        let edits = [
            Edit::AddTextClip {
                track: 0,
                start: 0,
                end: 200,
                prompt: "a person walks forward".into(),
            },
            Edit::AddTextClip {
                track: 0,
                start: 200,
                end: 400,
                prompt: "a person waves with the right hand".into(),
            },
            Edit::AddStyleClip {
                lane: LaneId::Style,
                start: 0,
                end: 200,
                reference: style("elderly"),
                strength: 1.0,
            },
            Edit::AddStyleClip {
                lane: LaneId::Style,
                start: 200,
                end: 400,
                reference: style("youthful"),
                strength: 1.0,
            },
            Edit::AddStyleClip {
                lane: LaneId::Part(BodyPart::LeftArm),
                start: 100,
                end: 300,
                reference: style("active"),
                strength: 1.0,
            },
        ];
        for e in edits {
            t.apply(e).expect("demo edits are valid");
        }
        t
    }

    pub fn frames(&self) -> u32 {
        self.frames
    }
    pub fn fps(&self) -> u32 {
        self.fps
    }
    pub fn text_tracks(&self) -> &[TextTrack] {
        &self.text_tracks
    }
    pub fn style_track(&self) -> &StyleTrack {
        &self.style
    }
    pub fn parts(&self) -> &PartLanes {
        &self.parts
    }
    pub fn part_lane(&self, part: BodyPart) -> &StyleTrack {
        &self.parts[part]
    }
    pub fn loop_region(&self) -> Option<(u32, u32)> {
        self.loop_region
    }

    /// The locked frame ranges of the take (sorted, disjoint).
    pub fn locks(&self) -> &[(u32, u32)] {
        &self.locks
    }
    /// The ruler's named frames, sorted by frame.
    pub fn markers(&self) -> &[Marker] {
        &self.markers
    }
    pub fn sampler(&self) -> &SamplerSettings {
        &self.sampler
    }
    pub fn project_dir(&self) -> Option<&Path> {
        self.project_dir.as_deref()
    }

    /// Every lane in display order: text tracks, whole-body style, then the parts.
    pub fn lanes(&self) -> Vec<LaneId> {
        let mut v: Vec<LaneId> = (0..self.text_tracks.len()).map(LaneId::Text).collect();
        v.push(LaneId::Style);
        v.extend(BodyPart::ALL.map(LaneId::Part));
        v
    }

    /// The style track behind a style lane, `None` for text lanes.
    pub fn style_lane(&self, lane: LaneId) -> Option<&StyleTrack> {
        match lane {
            LaneId::Text(_) => None,
            LaneId::Style => Some(&self.style),
            LaneId::Part(p) => Some(&self.parts[p]),
        }
    }

    /// Clips of a lane, in order, whatever their kind.
    pub fn lane_clips(&self, lane: LaneId) -> Vec<ClipRef<'_>> {
        match lane {
            LaneId::Text(i) => self
                .text_tracks
                .get(i)
                .map(|t| t.clips.iter().map(ClipRef::Text).collect())
                .unwrap_or_default(),
            _ => self
                .style_lane(lane)
                .map(|t| t.clips.iter().map(ClipRef::Style).collect())
                .unwrap_or_default(),
        }
    }

    /// Muted and solo flags of a lane.
    pub fn lane_flags(&self, lane: LaneId) -> Option<(bool, bool)> {
        match lane {
            LaneId::Text(i) => self.text_tracks.get(i).map(|t| (t.muted, t.solo)),
            _ => self.style_lane(lane).map(|t| (t.muted, t.solo)),
        }
    }

    /// Find a clip and the lane it is on.
    pub fn clip(&self, id: ClipId) -> Option<(LaneId, ClipRef<'_>)> {
        self.lanes().into_iter().find_map(|lane| {
            self.lane_clips(lane)
                .into_iter()
                .find(|c| c.id() == id)
                .map(|c| (lane, c))
        })
    }

    /// Every clip id, lane by lane.
    pub fn clip_ids(&self) -> Vec<ClipId> {
        self.lanes()
            .into_iter()
            .flat_map(|l| self.lane_clips(l).into_iter().map(|c| c.id()))
            .collect()
    }

    /// Ids of the clips whose interval contains `frame` (what "split at playhead" acts on).
    pub fn clips_at(&self, frame: u32) -> Vec<ClipId> {
        self.lanes()
            .into_iter()
            .flat_map(|l| self.lane_clips(l))
            .filter(|c| c.start() <= frame && frame < c.end())
            .map(|c| c.id())
            .collect()
    }

    /// The file a style reference points at: relative references are joined to the project directory.
    pub fn resolve_reference(&self, reference: &Path) -> PathBuf {
        match &self.project_dir {
            Some(dir) if reference.is_relative() => dir.join(reference),
            _ => reference.to_path_buf(),
        }
    }

    /// Say which directory relative references are relative to, without touching them (the app sets
    /// the install folder holding `assets/` for the demo, for instance).
    pub fn set_project_dir(&mut self, dir: Option<PathBuf>) {
        self.project_dir = dir;
    }

    /// Move the document to a new project directory (after "Save As"), rewriting relative references
    /// so they keep naming the same files, as `project::save` wrote them. Without a previous
    /// project dir, relative references were relative to the working directory. Not an edit: it
    /// changes where, not what.
    pub fn relocate(&mut self, dir: Option<PathBuf>) {
        let fix = |tl: &Timeline, r: &Path| -> PathBuf {
            let abs = std::path::absolute(tl.resolve_reference(r)).unwrap_or_else(|_| r.into());
            match &dir {
                Some(d) => relative_to(&abs, d).unwrap_or(abs),
                None => abs,
            }
        };
        let fixed: Vec<PathBuf> = self
            .style_clips()
            .map(|c| fix(self, &c.reference))
            .collect();
        for (c, r) in self.style_clips_mut().zip(fixed) {
            c.reference = r;
        }
        self.project_dir = dir;
    }

    /// Every style clip: whole-body track, then the part lanes in [`BodyPart::ALL`] order.
    pub fn style_clips(&self) -> impl Iterator<Item = &StyleClip> {
        std::iter::once(&self.style)
            .chain(self.parts.0.iter())
            .flat_map(|t| t.clips.iter())
    }

    /// Store a reference the way the document keeps them: relative to the project dir where possible.
    pub(crate) fn normalize_reference(&self, reference: PathBuf) -> PathBuf {
        match &self.project_dir {
            Some(d) if reference.is_absolute() => relative_to(&reference, d).unwrap_or(reference),
            _ => reference,
        }
    }

    pub(crate) fn style_clips_mut(&mut self) -> impl Iterator<Item = &mut StyleClip> {
        self.style
            .clips
            .iter_mut()
            .chain(self.parts.0.iter_mut().flat_map(|t| t.clips.iter_mut()))
    }

    pub(crate) fn alloc_id(&mut self) -> ClipId {
        let id = ClipId(self.next_id);
        self.next_id += 1;
        id
    }

    /// Check the invariants every edit keeps: lanes sorted and non-overlapping, clips inside
    /// `[0, frames)` and at least `MIN_CLIP_FRAMES` long, ids unique, values finite. The message names
    /// the lane and clip, so the project loader can pass it on.
    pub fn check(&self) -> Result<(), String> {
        if !(MIN_CLIP_FRAMES..=MAX_FRAMES).contains(&self.frames) {
            return Err(format!(
                "frames {} outside {MIN_CLIP_FRAMES}..={MAX_FRAMES}",
                self.frames
            ));
        }
        if self.text_tracks.is_empty() {
            return Err("no text track".into());
        }
        let mut seen = std::collections::HashSet::new();
        for lane in self.lanes() {
            let clips = self.lane_clips(lane);
            for (i, c) in clips.iter().enumerate() {
                if !seen.insert(c.id()) {
                    return Err(format!("{lane}: clip id {} used twice", c.id().0));
                }
                if c.id().0 >= self.next_id {
                    return Err(format!("{lane}: clip id {} not below next_id", c.id().0));
                }
                if c.end() > self.frames {
                    return Err(format!(
                        "{lane}: clip [{}, {}) ends beyond frames {}",
                        c.start(),
                        c.end(),
                        self.frames
                    ));
                }
                if c.end() < c.start() + MIN_CLIP_FRAMES {
                    return Err(format!(
                        "{lane}: clip [{}, {}) is shorter than {MIN_CLIP_FRAMES} frames",
                        c.start(),
                        c.end()
                    ));
                }
                if i > 0 && clips[i - 1].end() > c.start() {
                    return Err(format!(
                        "{lane}: clips [{}, {}) and [{}, {}) overlap",
                        clips[i - 1].start(),
                        clips[i - 1].end(),
                        c.start(),
                        c.end()
                    ));
                }
                if let ClipRef::Style(s) = c {
                    if !(0.0..=super::MAX_STRENGTH).contains(&s.strength) {
                        return Err(format!(
                            "{lane}: clip [{}, {}) strength {} outside 0..={}",
                            c.start(),
                            c.end(),
                            s.strength,
                            super::MAX_STRENGTH
                        ));
                    }
                }
            }
        }
        if let Some((s, e)) = self.loop_region {
            if s >= e || e > self.frames {
                return Err(format!(
                    "loop region [{s}, {e}) invalid for {} frames",
                    self.frames
                ));
            }
        }
        let mut last_end = 0;
        for &(s, e) in &self.locks {
            if s >= e || e > self.frames || s < last_end {
                return Err(format!(
                    "locked range [{s}, {e}) invalid for {} frames (ranges sorted, disjoint)",
                    self.frames
                ));
            }
            last_end = e;
        }
        if let Some(w) = self.markers.windows(2).find(|w| w[0].frame >= w[1].frame) {
            return Err(format!(
                "markers at {} and {} out of order",
                w[0].frame, w[1].frame
            ));
        }
        if let Some(m) = self.markers.iter().find(|m| m.frame > self.frames) {
            return Err(format!(
                "marker at {} past the end ({} frames)",
                m.frame, self.frames
            ));
        }
        self.sampler.validate().map_err(|e| format!("sampler {e}"))
    }
}
