//! BVH read and write.
//!
//! Reading is two passes. Our own pre-pass walks the whole text once: it parses the hierarchy
//! (iteratively, with limits on joint count and depth), checks the `MOTION` header, and counts the
//! values of every frame line against the channel count and the `Frames:` claim. Only text that passes
//! goes to bvh_anim, which then parses the numbers; the pre-pass accepts a subset of what bvh_anim
//! reads the same way, so bvh_anim never meets the input it panics on (a repeated `HIERARCHY`, an
//! unnamed `ROOT`, an unmatched `}`, a `CHANNELS` count it preallocates for) and never preallocates
//! for a frame count the file does not hold. The skeleton and channel layout come from the pre-pass
//! (bvh_anim drops a leaf joint that has no `End Site` and lets a root `End Site` overwrite the root
//! offset), the frame time and motion values from bvh_anim.

use super::IoError;
use crate::motion::{EulerOrder, Joint, Motion, Skeleton};
use glam::Vec3;
use std::borrow::Cow;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// What a BVH joint animates, kept so a file can be written back with its own layout.
#[derive(Clone, Debug, PartialEq)]
pub struct JointChannels {
    pub has_position: bool,
    pub order: EulerOrder,
}

/// A BVH file as read: the motion on its own skeleton plus the channel layout of each joint.
#[derive(Clone, Debug)]
pub struct BvhClip {
    pub motion: Motion,
    pub channels: Vec<JointChannels>,
}

/// Biggest file we read. Memory use is proportional to the file size, never to what it claims.
pub const MAX_FILE_BYTES: u64 = 1 << 30;
/// Most joints in one hierarchy (real rigs have tens to a few hundred).
pub const MAX_JOINTS: usize = 1024;
/// Deepest joint nesting accepted (the root is at depth 1).
pub const MAX_DEPTH: usize = 256;
/// Shortest frame time accepted, in seconds (100 000 fps).
pub const MIN_FRAME_TIME: f64 = 1e-5;

pub fn read_file(path: &Path) -> Result<BvhClip, IoError> {
    let meta = std::fs::metadata(path).map_err(|e| IoError::io(path, e))?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(too_big(path, meta.len()));
    }
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    parse(path, &bytes)
}

fn too_big(path: &Path, len: u64) -> IoError {
    IoError::invalid(
        path,
        format!("file is {len} bytes, more than the {MAX_FILE_BYTES} byte limit"),
    )
}

/// Parse BVH text; `path` only names the source in errors.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<BvhClip, IoError> {
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(too_big(path, bytes.len() as u64));
    }
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        IoError::parse(path, Some(line), "not UTF-8 text")
    })?;
    if text.trim().is_empty() {
        return Err(IoError::parse(path, None, "empty file"));
    }
    let text = unify_line_endings(text);
    let header = scan_header(path, &text)?;
    scan_frames(path, &text, &header)?;
    let bvh = run_bvh_anim(path, &text)?;
    build(path, &text, header, &bvh)
}

/// Old Mac files end lines with a lone `\r`; both parsers split on `\n`, so turn those into `\n`.
/// (`\r\n` needs nothing: `\r` is whitespace to both.)
fn unify_line_endings(text: &str) -> Cow<'_, str> {
    let b = text.as_bytes();
    let lone_cr = |i: usize| b[i] == b'\r' && b.get(i + 1) != Some(&b'\n');
    if !text.match_indices('\r').any(|(i, _)| lone_cr(i)) {
        return Cow::Borrowed(text);
    }
    let out: Vec<u8> = (0..b.len())
        .map(|i| if lone_cr(i) { b'\n' } else { b[i] })
        .collect();
    // Only ASCII bytes were replaced by ASCII bytes.
    Cow::Owned(String::from_utf8(out).unwrap_or_else(|_| text.to_string()))
}

/// Lines split on `\n` with 1-based numbers; `pos` is the byte offset of the next line.
struct Lines<'a> {
    text: &'a str,
    pos: usize,
    line: usize,
}

impl<'a> Iterator for Lines<'a> {
    type Item = (usize, &'a str);
    fn next(&mut self) -> Option<(usize, &'a str)> {
        if self.pos > self.text.len() {
            return None;
        }
        let rest = &self.text[self.pos..];
        let len = rest.find('\n').unwrap_or(rest.len());
        self.pos += len + 1;
        self.line += 1;
        Some((self.line, &rest[..len]))
    }
}

/// Motion-value slots of one joint's channels, as indices into a frame line.
#[derive(Clone, Debug, Default)]
struct Slots {
    rot: Option<[usize; 3]>,
    pos: Option<[usize; 3]>,
}

/// Everything the pre-pass learns before the frame lines.
struct Header {
    joints: Vec<Joint>,
    layouts: Vec<JointChannels>,
    slots: Vec<Slots>,
    num_channels: usize,
    frames: usize,
    frames_line: usize,
    /// Byte offset and line number of the first line after `Frame Time:`.
    data_start: usize,
    data_line: usize,
}

/// Per joint while its block is open.
struct Open {
    line: usize,
    has_offset: bool,
    has_channels: bool,
    has_end_site: bool,
}

#[derive(Clone, Copy, PartialEq)]
enum Block {
    Joint(usize),
    EndSite(usize),
}

/// Show a line in a message: trimmed and at most 40 characters.
fn quote(s: &str) -> String {
    let s = s.trim();
    if s.chars().count() > 40 {
        format!("'{}…'", s.chars().take(40).collect::<String>())
    } else {
        format!("'{s}'")
    }
}

/// The rest of a line after its first token.
fn rest_after<'a>(t: &'a str, kw: &str) -> &'a str {
    t[kw.len()..].trim()
}

/// A joint name both we and bvh_anim can read (bvh_anim takes the first word, splitting on `:` too).
fn check_name<'a>(
    path: &Path,
    line: usize,
    kw: &str,
    name: &'a str,
    seen: &mut HashMap<String, usize>,
) -> Result<&'a str, IoError> {
    let err = |m: String| Err(IoError::parse(path, Some(line), m));
    if name.is_empty() {
        return err(format!("{kw} has no name"));
    }
    if name.contains(['{', '}']) {
        return err(format!(
            "{kw} name {} holds a brace: '{{' and '}}' go on lines of their own",
            quote(name)
        ));
    }
    if !name.chars().any(|c| !(c.is_ascii_whitespace() || c == ':')) {
        return err(format!("{kw} name {} is not a usable name", quote(name)));
    }
    if let Some(first) = seen.insert(name.to_string(), line) {
        return err(format!(
            "joint name {} is used twice (first at line {first})",
            quote(name)
        ));
    }
    Ok(name)
}

fn parse_offset(path: &Path, line: usize, t: &str) -> Result<Vec3, IoError> {
    let vals: Vec<&str> = t.split_ascii_whitespace().skip(1).collect();
    if vals.len() != 3 {
        return Err(IoError::parse(
            path,
            Some(line),
            format!("OFFSET needs 3 numbers, found {}", vals.len()),
        ));
    }
    let mut v = [0f32; 3];
    for (k, s) in vals.iter().enumerate() {
        v[k] = match s.parse::<f32>() {
            Ok(x) if x.is_finite() => x,
            Ok(_) => {
                return Err(IoError::parse(
                    path,
                    Some(line),
                    format!("OFFSET value {} is not a finite number", quote(s)),
                ))
            }
            Err(_) => {
                return Err(IoError::parse(
                    path,
                    Some(line),
                    format!("OFFSET value {} is not a number", quote(s)),
                ))
            }
        };
    }
    Ok(Vec3::from_array(v))
}

/// `CHANNELS n name…` → layout and slots, starting at motion index `first`.
fn parse_channels(
    path: &Path,
    line: usize,
    t: &str,
    joint: &str,
    first: usize,
) -> Result<(JointChannels, Slots, usize), IoError> {
    let err = |m: String| Err(IoError::parse(path, Some(line), m));
    let mut toks = t.split_ascii_whitespace().skip(1);
    let Some(count) = toks.next() else {
        return err("CHANNELS has no count".into());
    };
    let names: Vec<&str> = toks.collect();
    let count: usize = match count.parse() {
        Ok(c) if count.bytes().all(|b| b.is_ascii_digit()) => c,
        _ => {
            return err(format!(
                "CHANNELS count {} is not a whole number",
                quote(count)
            ))
        }
    };
    if count != names.len() {
        return err(format!(
            "CHANNELS says {count} channels but lists {}",
            names.len()
        ));
    }
    // (is rotation, axis) per channel, in file order.
    let mut rot = Vec::new();
    let mut pos = [None; 3];
    let mut seen = [false; 6];
    for (k, name) in names.iter().enumerate() {
        let (is_rot, axis) = match *name {
            "Xposition" => (false, 0),
            "Yposition" => (false, 1),
            "Zposition" => (false, 2),
            "Xrotation" => (true, 0),
            "Yrotation" => (true, 1),
            "Zrotation" => (true, 2),
            other => {
                return err(format!(
                    "unknown channel {} (expected Xposition, Yposition, Zposition, Xrotation, \
                     Yrotation or Zrotation)",
                    quote(other)
                ))
            }
        };
        let id = axis + if is_rot { 3 } else { 0 };
        if seen[id] {
            return err(format!("channel {name} is listed twice"));
        }
        seen[id] = true;
        if is_rot {
            rot.push((axis, first + k));
        } else {
            pos[axis] = Some(first + k);
        }
    }
    let npos = pos.iter().flatten().count();
    if npos != 0 && npos != 3 {
        return err(format!(
            "joint {joint} has {npos} position channels (0 or 3 supported)"
        ));
    }
    let (order, rot_slots) = match rot.len() {
        0 => (EulerOrder::ZXY, None),
        3 => {
            let Some(order) = EulerOrder::from_axes([rot[0].0, rot[1].0, rot[2].0]) else {
                return err(format!("joint {joint} repeats a rotation axis"));
            };
            (order, Some([rot[0].1, rot[1].1, rot[2].1]))
        }
        n => {
            return err(format!(
                "joint {joint} has {n} rotation channels (0 or 3 supported)"
            ))
        }
    };
    let pos_slots = match pos {
        [Some(x), Some(y), Some(z)] => Some([x, y, z]),
        _ => None,
    };
    Ok((
        JointChannels {
            has_position: pos_slots.is_some(),
            order,
        },
        Slots {
            rot: rot_slots,
            pos: pos_slots,
        },
        count,
    ))
}

/// Parse everything up to and including `Frame Time:`.
fn scan_header(path: &Path, text: &str) -> Result<Header, IoError> {
    #[derive(PartialEq)]
    enum Phase {
        Start,
        Root,
        Body,
        AfterBody,
        Frames,
        FrameTime,
    }
    let at = |line: usize, m: String| IoError::parse(path, Some(line), m);
    let mut lines = Lines {
        text,
        pos: 0,
        line: 0,
    };
    let mut phase = Phase::Start;
    let mut joints: Vec<Joint> = Vec::new();
    let mut layouts: Vec<JointChannels> = Vec::new();
    let mut slots: Vec<Slots> = Vec::new();
    let mut open: Vec<Open> = Vec::new();
    let mut names: HashMap<String, usize> = HashMap::new();
    let mut stack: Vec<Block> = Vec::new();
    let mut pending: Option<(Block, usize)> = None;
    let mut depth = 0usize; // joint blocks open
    let mut num_channels = 0usize;
    let mut frames = 0usize;
    let mut frames_line = 0usize;

    let new_joint = |joints: &mut Vec<Joint>,
                     layouts: &mut Vec<JointChannels>,
                     slots: &mut Vec<Slots>,
                     open: &mut Vec<Open>,
                     name: &str,
                     parent: Option<usize>,
                     line: usize|
     -> Result<usize, IoError> {
        if joints.len() >= MAX_JOINTS {
            return Err(at(line, format!("more than {MAX_JOINTS} joints")));
        }
        joints.push(Joint {
            name: name.to_string(),
            parent,
            offset: Vec3::ZERO,
            end_site: None,
        });
        layouts.push(JointChannels {
            has_position: false,
            order: EulerOrder::ZXY,
        });
        slots.push(Slots::default());
        open.push(Open {
            line,
            has_offset: false,
            has_channels: false,
            has_end_site: false,
        });
        Ok(joints.len() - 1)
    };

    while let Some((line, raw)) = lines.next() {
        // ASCII whitespace only: where Unicode whitespace starts a line, bvh_anim's tokens and ours
        // could differ, so such a line is an error rather than a guess.
        let t = raw.trim_matches(|c: char| c.is_ascii_whitespace());
        let Some(first) = t.split_ascii_whitespace().next() else {
            continue;
        };
        let alone = t == first;
        match phase {
            Phase::Start => {
                if first != "HIERARCHY" {
                    return Err(at(
                        line,
                        format!(
                            "expected HIERARCHY at the start of the file, found {}",
                            quote(t)
                        ),
                    ));
                }
                if !alone {
                    return Err(at(line, "unexpected text after HIERARCHY".into()));
                }
                phase = Phase::Root;
            }
            Phase::Root => {
                if first == "HIERARCHY" {
                    return Err(at(line, "a second HIERARCHY section".into()));
                }
                if first != "ROOT" {
                    return Err(at(
                        line,
                        format!("expected ROOT after HIERARCHY, found {}", quote(t)),
                    ));
                }
                let name = check_name(path, line, "ROOT", rest_after(t, first), &mut names)?;
                let j = new_joint(
                    &mut joints,
                    &mut layouts,
                    &mut slots,
                    &mut open,
                    name,
                    None,
                    line,
                )?;
                pending = Some((Block::Joint(j), line));
                phase = Phase::Body;
            }
            Phase::Body => {
                if let Some((block, opened)) = pending.take() {
                    if t != "{" {
                        let what = match block {
                            Block::Joint(j) => format!("joint {}", joints[j].name),
                            Block::EndSite(j) => {
                                format!("the End Site of joint {}", joints[j].name)
                            }
                        };
                        return Err(at(
                            line,
                            format!(
                                "expected '{{' to open {what} (line {opened}), found {}",
                                quote(t)
                            ),
                        ));
                    }
                    if let Block::Joint(_) = block {
                        depth += 1;
                        if depth > MAX_DEPTH {
                            return Err(at(
                                line,
                                format!("joints nested deeper than {MAX_DEPTH} levels"),
                            ));
                        }
                    }
                    stack.push(block);
                    continue;
                }
                let Some(&top) = stack.last() else {
                    return Err(at(line, "text outside any joint block".into()));
                };
                let owner = match top {
                    Block::Joint(j) | Block::EndSite(j) => j,
                };
                let jname = joints[owner].name.clone();
                match (first, top) {
                    ("OFFSET", Block::Joint(j)) => {
                        if open[j].has_offset {
                            return Err(at(line, format!("a second OFFSET in joint {jname}")));
                        }
                        joints[j].offset = parse_offset(path, line, t)?;
                        open[j].has_offset = true;
                    }
                    ("OFFSET", Block::EndSite(j)) => {
                        if joints[j].end_site.is_some() {
                            return Err(at(
                                line,
                                format!("a second OFFSET in the End Site of joint {jname}"),
                            ));
                        }
                        joints[j].end_site = Some(parse_offset(path, line, t)?);
                    }
                    ("CHANNELS", Block::Joint(j)) => {
                        if open[j].has_channels {
                            return Err(at(line, format!("a second CHANNELS in joint {jname}")));
                        }
                        let (layout, s, n) = parse_channels(path, line, t, &jname, num_channels)?;
                        num_channels += n;
                        layouts[j] = layout;
                        slots[j] = s;
                        open[j].has_channels = true;
                    }
                    ("JOINT", Block::Joint(j)) => {
                        let name =
                            check_name(path, line, "JOINT", rest_after(t, first), &mut names)?;
                        let c = new_joint(
                            &mut joints,
                            &mut layouts,
                            &mut slots,
                            &mut open,
                            name,
                            Some(j),
                            line,
                        )?;
                        pending = Some((Block::Joint(c), line));
                    }
                    ("End", Block::Joint(j)) => {
                        if t.split_ascii_whitespace().collect::<Vec<_>>() != ["End", "Site"] {
                            return Err(at(
                                line,
                                format!("expected 'End Site', found {}", quote(t)),
                            ));
                        }
                        if open[j].has_end_site {
                            return Err(at(line, format!("a second End Site in joint {jname}")));
                        }
                        open[j].has_end_site = true;
                        pending = Some((Block::EndSite(j), line));
                    }
                    ("}", _) => {
                        if !alone {
                            return Err(at(line, "unexpected text after '}'".into()));
                        }
                        match top {
                            Block::Joint(j) => {
                                if !open[j].has_offset {
                                    return Err(at(
                                        open[j].line,
                                        format!("joint {jname} has no OFFSET"),
                                    ));
                                }
                                depth -= 1;
                            }
                            Block::EndSite(j) => {
                                if joints[j].end_site.is_none() {
                                    return Err(at(
                                        line,
                                        format!("the End Site of joint {jname} has no OFFSET"),
                                    ));
                                }
                            }
                        }
                        stack.pop();
                        if stack.is_empty() {
                            phase = Phase::AfterBody;
                        }
                    }
                    ("{", _) => {
                        return Err(at(
                            line,
                            "unexpected '{': a '{' only follows ROOT, JOINT or End Site".into(),
                        ))
                    }
                    ("HIERARCHY", _) => {
                        return Err(at(line, "a second HIERARCHY section".into()));
                    }
                    ("ROOT", _) => {
                        return Err(at(
                            line,
                            format!("a second ROOT inside joint {jname}: only one skeleton per file is supported"),
                        ));
                    }
                    ("MOTION", _) => {
                        let o = &open[owner];
                        return Err(at(
                            line,
                            format!(
                                "MOTION inside the hierarchy: joint {jname} (line {}) is missing its '}}'",
                                o.line
                            ),
                        ));
                    }
                    (_, Block::EndSite(_)) => {
                        return Err(at(
                            line,
                            format!(
                                "unexpected {} in the End Site of joint {jname}",
                                quote(first)
                            ),
                        ));
                    }
                    (_, Block::Joint(_)) => {
                        return Err(at(
                            line,
                            format!("unexpected {} in joint {jname}", quote(first)),
                        ));
                    }
                }
            }
            Phase::AfterBody => match first {
                "MOTION" if alone => phase = Phase::Frames,
                "ROOT" => {
                    return Err(at(
                        line,
                        "a second ROOT: only one skeleton per file is supported".into(),
                    ))
                }
                "HIERARCHY" => return Err(at(line, "a second HIERARCHY section".into())),
                "}" => {
                    return Err(at(
                        line,
                        "unmatched '}': the hierarchy is already closed".into(),
                    ))
                }
                _ => {
                    return Err(at(
                        line,
                        format!("expected MOTION after the hierarchy, found {}", quote(t)),
                    ))
                }
            },
            Phase::Frames => {
                let toks: Vec<&str> = t
                    .split(|c: char| c.is_ascii_whitespace() || c == ':')
                    .filter(|s| !s.is_empty())
                    .collect();
                if toks.len() != 2 || toks[0] != "Frames" || !t.starts_with("Frames") {
                    return Err(at(
                        line,
                        format!("expected 'Frames: <count>', found {}", quote(t)),
                    ));
                }
                frames = match toks[1].parse::<usize>() {
                    Ok(n) if toks[1].bytes().all(|b| b.is_ascii_digit()) => n,
                    _ => {
                        return Err(at(
                            line,
                            format!("frame count {} is not a whole number", quote(toks[1])),
                        ))
                    }
                };
                if frames == 0 {
                    return Err(at(line, "'Frames: 0': the clip has no frames".into()));
                }
                frames_line = line;
                phase = Phase::FrameTime;
            }
            Phase::FrameTime => {
                let toks: Vec<&str> = t.split_ascii_whitespace().collect();
                if toks.len() != 3 || toks[0] != "Frame" || toks[1] != "Time:" {
                    return Err(at(
                        line,
                        format!("expected 'Frame Time: <seconds>', found {}", quote(t)),
                    ));
                }
                let dt: f64 = toks[2].parse().map_err(|_| {
                    at(
                        line,
                        format!("frame time {} is not a number", quote(toks[2])),
                    )
                })?;
                if !(dt.is_finite() && dt > 0.0) {
                    return Err(at(
                        line,
                        format!("frame time {} is not a positive number of seconds", toks[2]),
                    ));
                }
                if dt < MIN_FRAME_TIME {
                    return Err(at(
                        line,
                        format!("frame time {dt} s is below the {MIN_FRAME_TIME} s minimum"),
                    ));
                }
                if num_channels == 0 {
                    return Err(at(line, "the hierarchy has no channels to animate".into()));
                }
                return Ok(Header {
                    joints,
                    layouts,
                    slots,
                    num_channels,
                    frames,
                    frames_line,
                    data_start: lines.pos.min(text.len()),
                    data_line: line + 1,
                });
            }
        }
    }
    let last = lines.line;
    Err(match phase {
        Phase::Start => IoError::parse(path, None, "empty file"),
        Phase::Root => at(last, "file ends after HIERARCHY: no ROOT joint".into()),
        Phase::Body => {
            let (what, opened) = match (pending, stack.last()) {
                (Some((Block::Joint(j), l)), _) => (format!("joint {}", joints[j].name), l),
                (Some((Block::EndSite(j), l)), _) => {
                    (format!("the End Site of joint {}", joints[j].name), l)
                }
                (None, Some(&Block::Joint(j))) => {
                    (format!("joint {}", joints[j].name), open[j].line)
                }
                (None, Some(&Block::EndSite(j))) => (
                    format!("the End Site of joint {}", joints[j].name),
                    open[j].line,
                ),
                (None, None) => ("the hierarchy".to_string(), last),
            };
            at(
                last,
                format!("file ends inside the hierarchy: {what} (line {opened}) is not closed"),
            )
        }
        Phase::AfterBody => at(
            last,
            "file ends after the hierarchy: no MOTION section".into(),
        ),
        Phase::Frames => at(last, "file ends before the 'Frames:' line".into()),
        Phase::FrameTime => at(last, "file ends before the 'Frame Time:' line".into()),
    })
}

/// Whitespace as bvh_anim's frame-line splitter sees it (ASCII part of Unicode White_Space).
#[inline]
fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n' | 0x0B | 0x0C)
}

/// Count the values of every frame line: each non-blank line must hold one value per channel, and
/// there must be exactly as many such lines as `Frames:` claims. Stops at the first surplus line, so
/// a claim of two billion frames costs nothing.
fn scan_frames(path: &Path, text: &str, h: &Header) -> Result<(), IoError> {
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

fn run_bvh_anim(path: &Path, text: &str) -> Result<bvh_anim::Bvh, IoError> {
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

fn build(path: &Path, text: &str, h: Header, bvh: &bvh_anim::Bvh) -> Result<BvhClip, IoError> {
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
    let frame_time = bvh.frame_time().as_secs_f64();
    if frame_time < MIN_FRAME_TIME {
        return Err(IoError::invalid(
            path,
            format!("frame time {frame_time} s is not a positive number"),
        ));
    }
    // "Frame Time: 0.0333333" means 30 fps: snap to a whole rate when it is that close.
    let raw_fps = 1.0 / frame_time;
    let fps = if (raw_fps - raw_fps.round()).abs() < 1e-3 * raw_fps {
        raw_fps.round()
    } else {
        raw_fps
    } as f32;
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
    Ok(BvhClip {
        motion,
        channels: h.layouts,
    })
}

/// Channel layout used when writing the model skeleton: the root translates, everything rotates ZXY
/// like the training data.
pub fn default_layout(skeleton: &Skeleton) -> Vec<JointChannels> {
    skeleton
        .joints
        .iter()
        .map(|j| JointChannels {
            has_position: j.parent.is_none(),
            order: EulerOrder::ZXY,
        })
        .collect()
}

/// A joint name as written: whitespace and braces become `_` (readers take one word per name), and a
/// name with nothing usable left becomes `joint<index>`.
fn bvh_name(name: &str, j: usize) -> String {
    let s: String = name
        .trim()
        .chars()
        .map(|c| {
            if c.is_whitespace() || c == '{' || c == '}' {
                '_'
            } else {
                c
            }
        })
        .collect();
    if s.chars().any(|c| c != ':') {
        s
    } else {
        format!("joint{j}")
    }
}

/// Number of whole frames the clip's buffers hold (guards against ragged buffers).
fn whole_frames(motion: &Motion) -> usize {
    let n = motion.num_joints();
    motion
        .rotations
        .len()
        .min(motion.translations.len())
        .checked_div(n)
        .unwrap_or(0)
}

/// BVH text for a clip: tabs, LF, values with 6 decimals. Joints are written in depth-first order from
/// the root, each with its rotation order from `layout`; the root always gets position channels (what
/// Blender expects), other joints only where their layout has them. Leaves get an `End Site` (zero
/// length when the skeleton has none). A joint missing from `layout` is written as ZXY with rotations
/// only; joints not reachable from the root are left out. Never panics; [`write_file`] checks the clip
/// first.
pub fn to_string(motion: &Motion, layout: &[JointChannels]) -> String {
    let sk = &motion.skeleton;
    let n = sk.len();
    let root = sk.joints.iter().position(|j| j.parent.is_none());
    let mut children = vec![Vec::new(); n];
    for (i, j) in sk.joints.iter().enumerate() {
        if let Some(p) = j.parent {
            if p < n && p != i {
                children[p].push(i);
            }
        }
    }
    let layout_of = |j: usize| {
        let mut l = layout.get(j).cloned().unwrap_or(JointChannels {
            has_position: false,
            order: EulerOrder::ZXY,
        });
        l.has_position |= Some(j) == root;
        l
    };
    let frames = whole_frames(motion);
    let mut s = String::with_capacity(4096 + frames * n * 40);
    s.push_str("HIERARCHY\n");
    // Depth-first with an explicit stack, so a deep chain cannot overflow the call stack.
    enum Step {
        Enter(usize, usize),
        Exit(usize, usize),
    }
    let mut order = Vec::with_capacity(n);
    let mut visited = vec![false; n];
    let mut stack: Vec<Step> = root.map(|r| Step::Enter(r, 0)).into_iter().collect();
    while let Some(step) = stack.pop() {
        match step {
            Step::Enter(j, depth) => {
                if visited[j] {
                    continue;
                }
                visited[j] = true;
                order.push(j);
                let ind = "\t".repeat(depth);
                let joint = &sk.joints[j];
                let kw = if Some(j) == root { "ROOT" } else { "JOINT" };
                let o = joint.offset;
                let _ = writeln!(s, "{ind}{kw} {}", bvh_name(&joint.name, j));
                let _ = writeln!(s, "{ind}{{");
                let _ = writeln!(s, "{ind}\tOFFSET {:.6} {:.6} {:.6}", z(o.x), z(o.y), z(o.z));
                let l = layout_of(j);
                let rot = l.order.channel_names().join(" ");
                if l.has_position {
                    let _ = writeln!(s, "{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot}");
                } else {
                    let _ = writeln!(s, "{ind}\tCHANNELS 3 {rot}");
                }
                stack.push(Step::Exit(j, depth));
                for &c in children[j].iter().rev() {
                    stack.push(Step::Enter(c, depth + 1));
                }
            }
            Step::Exit(j, depth) => {
                let ind = "\t".repeat(depth);
                if children[j].is_empty() {
                    let e = sk.joints[j].end_site.unwrap_or(Vec3::ZERO);
                    let _ = writeln!(
                        s,
                        "{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {:.6} {:.6} {:.6}\n{ind}\t}}",
                        z(e.x),
                        z(e.y),
                        z(e.z)
                    );
                }
                let _ = writeln!(s, "{ind}}}");
            }
        }
    }
    let layouts: Vec<JointChannels> = order.iter().map(|&j| layout_of(j)).collect();
    let _ = writeln!(
        s,
        "MOTION\nFrames: {frames}\nFrame Time: {:.8}",
        1.0 / motion.fps as f64
    );
    for f in 0..frames {
        let rots = &motion.rotations[f * n..(f + 1) * n];
        let trans = &motion.translations[f * n..(f + 1) * n];
        for (k, (&j, l)) in order.iter().zip(&layouts).enumerate() {
            if k > 0 {
                s.push(' ');
            }
            if l.has_position {
                let t = trans[j];
                let _ = write!(s, "{:.6} {:.6} {:.6} ", z(t.x), z(t.y), z(t.z));
            }
            let [a, b, c] = l.order.from_quat(rots[j]);
            let _ = write!(s, "{:.6} {:.6} {:.6}", z(a), z(b), z(c));
        }
        s.push('\n');
    }
    s
}

/// No "-0.000000" in the output.
fn z(v: f32) -> f32 {
    if v.abs() < 5e-7 {
        0.0
    } else {
        v
    }
}

/// Check that a clip can be written as a BVH file that reads back the same.
pub fn check_writable(
    path: &Path,
    motion: &Motion,
    layout: &[JointChannels],
) -> Result<(), IoError> {
    let bad = |m: String| Err(IoError::invalid(path, format!("cannot write BVH: {m}")));
    let sk = &motion.skeleton;
    let n = sk.len();
    if n == 0 {
        return bad("the skeleton has no joints".into());
    }
    if n > MAX_JOINTS {
        return bad(format!("{n} joints, more than {MAX_JOINTS}"));
    }
    if !sk.is_topologically_ordered() {
        return bad("joint hierarchy is not in parent-before-child order with one root".into());
    }
    if layout.len() != n {
        return bad(format!("{} channel layouts for {n} joints", layout.len()));
    }
    let frames = motion.num_frames();
    if frames == 0 {
        return bad("the clip has no frames".into());
    }
    if motion.rotations.len() != frames * n || motion.translations.len() != frames * n {
        return bad("rotation and translation buffers do not hold whole frames".into());
    }
    if !(motion.fps.is_finite() && motion.fps > 0.0 && (1.0 / motion.fps as f64) >= MIN_FRAME_TIME)
    {
        return bad(format!("frame rate {} is not usable", motion.fps));
    }
    let mut depth = vec![0usize; n];
    let mut names = HashMap::new();
    for (j, joint) in sk.joints.iter().enumerate() {
        depth[j] = joint.parent.map_or(1, |p| depth[p] + 1);
        if depth[j] > MAX_DEPTH {
            return bad(format!("joints nested deeper than {MAX_DEPTH} levels"));
        }
        let name = bvh_name(&joint.name, j);
        if let Some(first) = names.insert(name.clone(), j) {
            return bad(format!("joints {first} and {j} are both named {name}"));
        }
        let finite = |v: Vec3| v.is_finite();
        if !finite(joint.offset) || !joint.end_site.is_none_or(finite) {
            return bad(format!("joint {name} has a non-finite offset"));
        }
    }
    if let Some(i) = motion.rotations.iter().position(|q| !q.is_finite()) {
        return bad(format!(
            "non-finite rotation at frame {}, joint {}",
            i / n,
            i % n
        ));
    }
    if let Some(i) = motion.translations.iter().position(|t| !t.is_finite()) {
        return bad(format!(
            "non-finite translation at frame {}, joint {}",
            i / n,
            i % n
        ));
    }
    Ok(())
}

/// Write atomically (temp file in the same folder, then rename), after [`check_writable`].
pub fn write_file(path: &Path, motion: &Motion, layout: &[JointChannels]) -> Result<(), IoError> {
    check_writable(path, motion, layout)?;
    super::write_atomic(path, to_string(motion, layout).as_bytes())
}
