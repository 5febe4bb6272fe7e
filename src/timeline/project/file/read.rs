//! Reading a project file's schema into a [`Timeline`]: every range, id and reference checked, with
//! a message that names the field.

use super::*;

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

pub(in crate::timeline::project) fn from_file(
    f: FileProject,
    project_dir: Option<PathBuf>,
) -> Result<Timeline, String> {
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
