//! The frame lines: the pre-pass's count of their values, bvh_anim's parse of the numbers, and the
//! clip built from the header and those numbers.

use super::header::Header;
use super::{quote, BvhClip, Lines, MIN_FRAME_TIME};
use crate::io::IoError;
use crate::motion::{Motion, Skeleton};
use glam::Vec3;
use std::path::Path;

/// Whitespace as bvh_anim's frame-line splitter sees it (ASCII part of Unicode White_Space).
#[inline]
fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n' | 0x0B | 0x0C)
}

/// Count the values of every frame line: each non-blank line must hold one value per channel, and
/// there must be exactly as many such lines as `Frames:` claims. Stops at the first surplus line, so
/// a claim of two billion frames costs nothing.
pub(super) fn scan_frames(path: &Path, text: &str, h: &Header) -> Result<(), IoError> {
    let data = &text.as_bytes()[h.data_start..];
    let mut frames = 0usize;
    for (line, piece) in (h.data_line..).zip(data.split(|&b| b == b'\n')) {
        let mut count = 0usize;
        let mut in_tok = false;
        let mut ascii = true;
        for &b in piece {
            let ws = is_ws(b);
            count += (!ws && !in_tok) as usize;
            in_tok = !ws;
            ascii &= b < 0x80;
        }
        if !ascii {
            return Err(IoError::parse(
                path,
                Some(line),
                "non-ASCII character in the motion data",
            ));
        }
        if count != 0 {
            if count != h.num_channels {
                return Err(IoError::parse(
                    path,
                    Some(line),
                    format!(
                        "frame line has {count} values but the hierarchy has {} channels",
                        h.num_channels
                    ),
                ));
            }
            frames += 1;
            if frames > h.frames {
                return Err(IoError::parse(
                    path,
                    Some(line),
                    format!(
                        "more frame lines than the {} that 'Frames:' (line {}) claims",
                        h.frames, h.frames_line
                    ),
                ));
            }
        }
    }
    if frames < h.frames {
        return Err(IoError::parse(
            path,
            Some(h.frames_line),
            format!(
                "'Frames:' claims {} frames but only {frames} frame lines follow (truncated file?)",
                h.frames
            ),
        ));
    }
    Ok(())
}

/// Longest number handed to bvh_anim as written. Its float parser (lexical-core 0.4) overflows
/// an integer on mantissas of more than ~19 digits: a panic with overflow checks (found by fuzzing,
/// `scripts/fuzz.sh retarget`), a wrong value without them.
const MAX_VALUE_CHARS: usize = 20;

/// The text with every longer number respelled as the shortest decimal of its f32 (the value Rust's
/// correctly rounded parse gives), or `None` when no number is that long: the motion values, the
/// `OFFSET` values and the frame time (the numbers bvh_anim parses). Whitespace and lines stay as
/// they are, so line numbers in errors do not move. A long token that Rust does not read as a number
/// is an error here: bvh_anim's parser could read a prefix of it and overflow just the same.
pub(super) fn respell_long_values(
    path: &Path,
    text: &str,
    h: &Header,
) -> Result<Option<String>, IoError> {
    let mut out: Option<String> = None;
    let mut at = 0;
    for (i, line) in text.split('\n').enumerate() {
        let respelled = respell_line(path, line, i + 1, at >= h.data_start)?;
        match (respelled, out.as_mut()) {
            (Some(new), None) => {
                let mut o = String::with_capacity(text.len());
                o.push_str(&text[..at]);
                o.push_str(&new);
                out = Some(o);
            }
            (Some(new), Some(o)) => o.push_str(&new),
            (None, Some(o)) => o.push_str(line),
            (None, None) => {}
        }
        if let Some(o) = out.as_mut() {
            if at + line.len() < text.len() {
                o.push('\n');
            }
        }
        at += line.len() + 1;
    }
    Ok(out)
}

/// One line of [`respell_long_values`] (`line_no` counted from 1; `motion`: a frame line), or
/// `None` when it holds no long number bvh_anim parses.
fn respell_line(
    path: &Path,
    line: &str,
    line_no: usize,
    motion: bool,
) -> Result<Option<String>, IoError> {
    let is_sep = |c: char| c.is_ascii() && is_ws(c as u8);
    let mut words = line.split(is_sep).filter(|t| !t.is_empty());
    // Leading words that are not numbers.
    let skip = if motion {
        0
    } else {
        match (words.next(), words.next()) {
            (Some("OFFSET"), _) => 1,
            (Some("Frame"), Some(t)) if t.starts_with("Time") => 2,
            _ => return Ok(None),
        }
    };
    let long = |t: &str| t.len() > MAX_VALUE_CHARS;
    if !line
        .split(is_sep)
        .filter(|t| !t.is_empty())
        .skip(skip)
        .any(long)
    {
        return Ok(None);
    }
    let mut out = String::with_capacity(line.len());
    let (mut rest, mut word) = (line, 0);
    while !rest.is_empty() {
        let ws = rest.find(|c: char| !is_sep(c)).unwrap_or(rest.len());
        out.push_str(&rest[..ws]);
        rest = &rest[ws..];
        let end = rest.find(is_sep).unwrap_or(rest.len());
        let tok = &rest[..end];
        if word >= skip && long(tok) {
            let Ok(v) = tok.parse::<f32>() else {
                let what = if motion {
                    format!("motion value {}", word + 1)
                } else {
                    "value".to_string()
                };
                return Err(IoError::parse(
                    path,
                    Some(line_no),
                    format!("{what} ({}) is not a number", quote(tok)),
                ));
            };
            out.push_str(&format!("{v:?}"));
        } else {
            out.push_str(tok);
        }
        word += !tok.is_empty() as usize;
        rest = &rest[end..];
    }
    Ok(Some(out))
}

/// Line number and text of the `index`-th value of frame `f` (for error messages only).
fn locate_value(text: &str, h: &Header, f: usize, index: usize) -> (Option<usize>, String) {
    let lines = Lines {
        text: &text[h.data_start..],
        pos: 0,
        line: h.data_line - 1,
    };
    lines
        .filter(|(_, l)| !l.trim().is_empty())
        .nth(f)
        .map(|(n, l)| {
            let tok = l.split_ascii_whitespace().nth(index).unwrap_or("");
            (Some(n), quote(tok))
        })
        .unwrap_or((None, String::new()))
}

/// bvh_anim's parse of text the pre-pass accepted: the frame time and the motion values, its errors
/// worded like ours (with a line where it has one).
pub(super) fn run_bvh_anim(path: &Path, text: &str) -> Result<bvh_anim::Bvh, IoError> {
    use bvh_anim::errors::{LoadErrorKind, LoadMotionError};
    // The pre-pass rules out every input bvh_anim 0.4 is known to panic on; this is a last resort.
    match std::panic::catch_unwind(|| bvh_anim::from_str(text)) {
        Ok(Ok(b)) => Ok(b),
        Ok(Err(e)) => Err(match e.kind() {
            LoadErrorKind::Motion(LoadMotionError::ParseMotionSection {
                channel_index,
                line,
                ..
            }) => {
                let tok = text
                    .lines()
                    .nth(*line)
                    .and_then(|l| l.split_whitespace().nth(*channel_index))
                    .unwrap_or("");
                IoError::parse(
                    path,
                    Some(line + 1),
                    format!(
                        "motion value {} ({}) is not a number",
                        channel_index + 1,
                        quote(tok)
                    ),
                )
            }
            LoadErrorKind::Motion(m) => IoError::parse(
                path,
                e.line().map(|l| l + 1),
                format!("bad motion data: {m}"),
            ),
            LoadErrorKind::Joints(j) => {
                IoError::parse(path, e.line().map(|l| l + 1), format!("bad hierarchy: {j}"))
            }
        }),
        Err(_) => Err(IoError::parse(
            path,
            None,
            "malformed BVH (the parser gave up)",
        )),
    }
}

/// The clip: skeleton and channel layout from the pre-pass, frame rate and values from bvh_anim.
pub(super) fn build(
    path: &Path,
    text: &str,
    h: Header,
    bvh: &bvh_anim::Bvh,
) -> Result<BvhClip, IoError> {
    check_agreement(path, &h, bvh)?;
    let fps = frame_rate(path, bvh)?;
    let skeleton = Skeleton {
        joints: h.joints.clone(),
    };
    let mut motion = Motion::rest(skeleton, fps, h.frames);
    for (f, frame) in bvh.frames().enumerate() {
        let values = frame.as_slice();
        if values.len() != h.num_channels {
            return Err(IoError::invalid(path, "bvh_anim returned a short frame"));
        }
        if let Some(bad) = values.iter().position(|v| !v.is_finite()) {
            let (line, tok) = locate_value(text, &h, f, bad);
            return Err(IoError::parse(
                path,
                line,
                format!("motion value {} ({tok}) is not a finite number", bad + 1),
            ));
        }
        if let Some(big) = values.iter().position(|v| v.abs() > super::MAX_MAGNITUDE) {
            let (line, tok) = locate_value(text, &h, f, big);
            return Err(IoError::parse(
                path,
                line,
                format!(
                    "motion value {} ({tok}) is larger than the {:e} limit",
                    big + 1,
                    super::MAX_MAGNITUDE
                ),
            ));
        }
        pose_frame(&mut motion, &h, f, values);
    }
    Ok(BvhClip {
        motion,
        channels: h.layouts,
    })
}

/// The two parsers must have read the same shape, or the slots would index the wrong values.
fn check_agreement(path: &Path, h: &Header, bvh: &bvh_anim::Bvh) -> Result<(), IoError> {
    if bvh.num_channels() != h.num_channels || bvh.num_frames() != h.frames {
        return Err(IoError::invalid(
            path,
            format!(
                "bvh_anim read {} channels × {} frames where the pre-check found {} × {}",
                bvh.num_channels(),
                bvh.num_frames(),
                h.num_channels,
                h.frames
            ),
        ));
    }
    Ok(())
}

/// Frames per second from bvh_anim's frame time (whole nanoseconds), snapped to a whole rate when
/// it is that close.
fn frame_rate(path: &Path, bvh: &bvh_anim::Bvh) -> Result<f32, IoError> {
    let frame_time = bvh.frame_time().as_secs_f64();
    if frame_time < MIN_FRAME_TIME {
        return Err(IoError::invalid(
            path,
            format!("frame time {frame_time} s is not a positive number"),
        ));
    }
    Ok(snap_fps(frame_time))
}

/// "Frame Time: 0.0333333" means 30 fps: the rate, snapped to a whole one when it is that close.
pub(super) fn snap_fps(frame_time: f64) -> f32 {
    let raw_fps = 1.0 / frame_time;
    (if (raw_fps - raw_fps.round()).abs() < 1e-3 * raw_fps {
        raw_fps.round()
    } else {
        raw_fps
    }) as f32
}

/// Set frame `f` of `motion` from one frame line's values (joints without rotation or position
/// channels keep their rest values).
fn pose_frame(motion: &mut Motion, h: &Header, f: usize, values: &[f32]) {
    let n = h.slots.len();
    let (rots, trans) = (
        &mut motion.rotations[f * n..(f + 1) * n],
        &mut motion.translations[f * n..(f + 1) * n],
    );
    for (j, s) in h.slots.iter().enumerate() {
        if let Some([a, b, c]) = s.rot {
            rots[j] = h.layouts[j]
                .order
                .to_quat([values[a], values[b], values[c]]);
        }
        if let Some([x, y, z]) = s.pos {
            trans[j] = Vec3::new(values[x], values[y], values[z]);
        }
    }
}
