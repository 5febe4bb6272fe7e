//! The pre-pass over the header: `HIERARCHY` (joints, offsets, channels) and the `MOTION` lines up
//! to `Frame Time:`. It is iterative, with limits on joint count and depth, and it accepts only text
//! that bvh_anim reads the same way (see the module doc of [`super`]).

use super::fields::{check_name, parse_channels, parse_offset, rest_after, Slots};
use super::{quote, JointChannels, Lines, MAX_DEPTH, MAX_FRAME_TIME, MAX_JOINTS, MIN_FRAME_TIME};
use crate::io::IoError;
use crate::motion::{EulerOrder, Joint};
use glam::Vec3;
use std::collections::HashMap;
use std::path::Path;

/// Everything the pre-pass learns before the frame lines.
pub(super) struct Header {
    pub(super) joints: Vec<Joint>,
    pub(super) layouts: Vec<JointChannels>,
    pub(super) slots: Vec<Slots>,
    pub(super) num_channels: usize,
    pub(super) frames: usize,
    pub(super) frames_line: usize,
    /// Byte offset and line number of the first line after `Frame Time:`.
    pub(super) data_start: usize,
    pub(super) data_line: usize,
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

/// Where the header scan is; each phase accepts only the lines that may come next.
#[derive(Clone, Copy, PartialEq)]
enum Phase {
    Start,
    Root,
    Body,
    AfterBody,
    Frames,
    FrameTime,
}

/// One non-blank header line, trimmed, with its first token (every phase dispatches on it).
struct HeaderLine<'t> {
    line: usize,
    t: &'t str,
    first: &'t str,
    /// The line is its first token and nothing else.
    alone: bool,
}

/// The pre-pass's state while it reads the header: the joints so far and the blocks still open.
struct Scan<'p> {
    path: &'p Path,
    phase: Phase,
    joints: Vec<Joint>,
    layouts: Vec<JointChannels>,
    slots: Vec<Slots>,
    open: Vec<Open>,
    names: HashMap<String, usize>,
    stack: Vec<Block>,
    /// A block named on an earlier line whose `{` is expected next, with that line.
    pending: Option<(Block, usize)>,
    /// Joint blocks open.
    depth: usize,
    num_channels: usize,
    frames: usize,
    frames_line: usize,
}

/// Parse everything up to and including `Frame Time:`.
pub(super) fn scan_header(path: &Path, text: &str) -> Result<Header, IoError> {
    let mut lines = Lines {
        text,
        pos: 0,
        line: 0,
    };
    let mut scan = Scan::new(path);
    while let Some((line, raw)) = lines.next() {
        // ASCII whitespace only: where Unicode whitespace starts a line, bvh_anim's tokens and ours
        // could differ, so such a line is an error rather than a guess.
        let t = raw.trim_matches(|c: char| c.is_ascii_whitespace());
        let Some(first) = t.split_ascii_whitespace().next() else {
            continue;
        };
        let l = HeaderLine {
            line,
            t,
            first,
            alone: t == first,
        };
        match scan.phase {
            Phase::Start => scan.start(&l)?,
            Phase::Root => scan.root(&l)?,
            Phase::Body => scan.body(&l)?,
            Phase::AfterBody => scan.after_body(&l)?,
            Phase::Frames => scan.frames(&l)?,
            Phase::FrameTime => {
                scan.frame_time(&l)?;
                return Ok(scan.finish(lines.pos.min(text.len()), line + 1));
            }
        }
    }
    Err(scan.ended(lines.line))
}

impl<'p> Scan<'p> {
    fn new(path: &'p Path) -> Self {
        Scan {
            path,
            phase: Phase::Start,
            joints: Vec::new(),
            layouts: Vec::new(),
            slots: Vec::new(),
            open: Vec::new(),
            names: HashMap::new(),
            stack: Vec::new(),
            pending: None,
            depth: 0,
            num_channels: 0,
            frames: 0,
            frames_line: 0,
        }
    }

    /// An error at `line` of this file.
    fn at(&self, line: usize, m: String) -> IoError {
        IoError::parse(self.path, Some(line), m)
    }

    /// Add a joint with no offset or channels yet (its block gives them), within [`MAX_JOINTS`].
    fn new_joint(
        &mut self,
        name: &str,
        parent: Option<usize>,
        line: usize,
    ) -> Result<usize, IoError> {
        if self.joints.len() >= MAX_JOINTS {
            return Err(self.at(line, format!("more than {MAX_JOINTS} joints")));
        }
        self.joints.push(Joint {
            name: name.to_string(),
            parent,
            offset: Vec3::ZERO,
            end_site: None,
        });
        self.layouts.push(JointChannels {
            has_position: false,
            order: EulerOrder::ZXY,
        });
        self.slots.push(Slots::default());
        self.open.push(Open {
            line,
            has_offset: false,
            has_channels: false,
            has_end_site: false,
        });
        Ok(self.joints.len() - 1)
    }

    /// The first line must be `HIERARCHY` alone.
    fn start(&mut self, l: &HeaderLine) -> Result<(), IoError> {
        if l.first != "HIERARCHY" {
            return Err(self.at(
                l.line,
                format!(
                    "expected HIERARCHY at the start of the file, found {}",
                    quote(l.t)
                ),
            ));
        }
        if !l.alone {
            return Err(self.at(l.line, "unexpected text after HIERARCHY".into()));
        }
        self.phase = Phase::Root;
        Ok(())
    }

    /// `ROOT name` opens the one skeleton.
    fn root(&mut self, l: &HeaderLine) -> Result<(), IoError> {
        if l.first == "HIERARCHY" {
            return Err(self.at(l.line, "a second HIERARCHY section".into()));
        }
        if l.first != "ROOT" {
            return Err(self.at(
                l.line,
                format!("expected ROOT after HIERARCHY, found {}", quote(l.t)),
            ));
        }
        let name = check_name(
            self.path,
            l.line,
            "ROOT",
            rest_after(l.t, l.first),
            &mut self.names,
        )?;
        let j = self.new_joint(name, None, l.line)?;
        self.pending = Some((Block::Joint(j), l.line));
        self.phase = Phase::Body;
        Ok(())
    }

    /// A line inside the hierarchy: the `{` a block needs, or one line of the innermost open block.
    fn body(&mut self, l: &HeaderLine) -> Result<(), IoError> {
        if let Some((block, opened)) = self.pending.take() {
            return self.open_block(l, block, opened);
        }
        let Some(&top) = self.stack.last() else {
            return Err(self.at(l.line, "text outside any joint block".into()));
        };
        let owner = match top {
            Block::Joint(j) | Block::EndSite(j) => j,
        };
        let jname = self.joints[owner].name.clone();
        match (l.first, top) {
            ("OFFSET", Block::Joint(j)) => self.joint_offset(l, j, &jname),
            ("OFFSET", Block::EndSite(j)) => self.end_site_offset(l, j, &jname),
            ("CHANNELS", Block::Joint(j)) => self.channels(l, j, &jname),
            ("JOINT", Block::Joint(j)) => self.child_joint(l, j),
            ("End", Block::Joint(j)) => self.end_site(l, j, &jname),
            ("}", _) => self.close_block(l, top, &jname),
            _ => Err(self.misplaced(l, top, owner, &jname)),
        }
    }

    /// The `{` after `ROOT`, `JOINT` or `End Site`; joint blocks count towards [`MAX_DEPTH`].
    fn open_block(&mut self, l: &HeaderLine, block: Block, opened: usize) -> Result<(), IoError> {
        if l.t != "{" {
            let what = match block {
                Block::Joint(j) => format!("joint {}", self.joints[j].name),
                Block::EndSite(j) => {
                    format!("the End Site of joint {}", self.joints[j].name)
                }
            };
            return Err(self.at(
                l.line,
                format!(
                    "expected '{{' to open {what} (line {opened}), found {}",
                    quote(l.t)
                ),
            ));
        }
        if let Block::Joint(_) = block {
            self.depth += 1;
            if self.depth > MAX_DEPTH {
                return Err(self.at(
                    l.line,
                    format!("joints nested deeper than {MAX_DEPTH} levels"),
                ));
            }
        }
        self.stack.push(block);
        Ok(())
    }

    /// A joint's one `OFFSET`.
    fn joint_offset(&mut self, l: &HeaderLine, j: usize, jname: &str) -> Result<(), IoError> {
        if self.open[j].has_offset {
            return Err(self.at(l.line, format!("a second OFFSET in joint {jname}")));
        }
        self.joints[j].offset = parse_offset(self.path, l.line, l.t)?;
        self.open[j].has_offset = true;
        Ok(())
    }

    /// The one `OFFSET` of a joint's End Site.
    fn end_site_offset(&mut self, l: &HeaderLine, j: usize, jname: &str) -> Result<(), IoError> {
        if self.joints[j].end_site.is_some() {
            return Err(self.at(
                l.line,
                format!("a second OFFSET in the End Site of joint {jname}"),
            ));
        }
        self.joints[j].end_site = Some(parse_offset(self.path, l.line, l.t)?);
        Ok(())
    }

    /// A joint's one `CHANNELS`; its values take the next slots of every frame line.
    fn channels(&mut self, l: &HeaderLine, j: usize, jname: &str) -> Result<(), IoError> {
        if self.open[j].has_channels {
            return Err(self.at(l.line, format!("a second CHANNELS in joint {jname}")));
        }
        let (layout, s, n) = parse_channels(self.path, l.line, l.t, jname, self.num_channels)?;
        self.num_channels += n;
        self.layouts[j] = layout;
        self.slots[j] = s;
        self.open[j].has_channels = true;
        Ok(())
    }

    /// `JOINT name` inside joint `parent`: its `{` comes next.
    fn child_joint(&mut self, l: &HeaderLine, parent: usize) -> Result<(), IoError> {
        let name = check_name(
            self.path,
            l.line,
            "JOINT",
            rest_after(l.t, l.first),
            &mut self.names,
        )?;
        let c = self.new_joint(name, Some(parent), l.line)?;
        self.pending = Some((Block::Joint(c), l.line));
        Ok(())
    }

    /// A joint's one `End Site`: its `{` comes next.
    fn end_site(&mut self, l: &HeaderLine, j: usize, jname: &str) -> Result<(), IoError> {
        if l.t.split_ascii_whitespace().collect::<Vec<_>>() != ["End", "Site"] {
            return Err(self.at(l.line, format!("expected 'End Site', found {}", quote(l.t))));
        }
        if self.open[j].has_end_site {
            return Err(self.at(l.line, format!("a second End Site in joint {jname}")));
        }
        self.open[j].has_end_site = true;
        self.pending = Some((Block::EndSite(j), l.line));
        Ok(())
    }

    /// `}` closes the innermost block, which must have had its `OFFSET`; closing the root ends the
    /// hierarchy.
    fn close_block(&mut self, l: &HeaderLine, top: Block, jname: &str) -> Result<(), IoError> {
        if !l.alone {
            return Err(self.at(l.line, "unexpected text after '}'".into()));
        }
        match top {
            Block::Joint(j) => {
                if !self.open[j].has_offset {
                    return Err(self.at(self.open[j].line, format!("joint {jname} has no OFFSET")));
                }
                self.depth -= 1;
            }
            Block::EndSite(j) => {
                if self.joints[j].end_site.is_none() {
                    return Err(self.at(
                        l.line,
                        format!("the End Site of joint {jname} has no OFFSET"),
                    ));
                }
            }
        }
        self.stack.pop();
        if self.stack.is_empty() {
            self.phase = Phase::AfterBody;
        }
        Ok(())
    }

    /// The error for a line that does not belong in the open block `top` of joint `owner`.
    fn misplaced(&self, l: &HeaderLine, top: Block, owner: usize, jname: &str) -> IoError {
        match (l.first, top) {
            ("{", _) => self.at(
                l.line,
                "unexpected '{': a '{' only follows ROOT, JOINT or End Site".into(),
            ),
            ("HIERARCHY", _) => self.at(l.line, "a second HIERARCHY section".into()),
            ("ROOT", _) => self.at(
                l.line,
                format!(
                    "a second ROOT inside joint {jname}: only one skeleton per file is supported"
                ),
            ),
            ("MOTION", _) => {
                let o = &self.open[owner];
                self.at(
                    l.line,
                    format!(
                        "MOTION inside the hierarchy: joint {jname} (line {}) is missing its '}}'",
                        o.line
                    ),
                )
            }
            (_, Block::EndSite(_)) => self.at(
                l.line,
                format!(
                    "unexpected {} in the End Site of joint {jname}",
                    quote(l.first)
                ),
            ),
            (_, Block::Joint(_)) => self.at(
                l.line,
                format!("unexpected {} in joint {jname}", quote(l.first)),
            ),
        }
    }

    /// After the root's `}`, only `MOTION` alone may follow.
    fn after_body(&mut self, l: &HeaderLine) -> Result<(), IoError> {
        match l.first {
            "MOTION" if l.alone => {
                self.phase = Phase::Frames;
                Ok(())
            }
            "ROOT" => Err(self.at(
                l.line,
                "a second ROOT: only one skeleton per file is supported".into(),
            )),
            "HIERARCHY" => Err(self.at(l.line, "a second HIERARCHY section".into())),
            "}" => Err(self.at(
                l.line,
                "unmatched '}': the hierarchy is already closed".into(),
            )),
            _ => Err(self.at(
                l.line,
                format!("expected MOTION after the hierarchy, found {}", quote(l.t)),
            )),
        }
    }

    /// `Frames: <count>`, a whole number above zero (tokens split as bvh_anim splits them).
    fn frames(&mut self, l: &HeaderLine) -> Result<(), IoError> {
        let t = l.t;
        let toks: Vec<&str> = t
            .split(|c: char| c.is_ascii_whitespace() || c == ':')
            .filter(|s| !s.is_empty())
            .collect();
        if toks.len() != 2 || toks[0] != "Frames" || !t.starts_with("Frames") {
            return Err(self.at(
                l.line,
                format!("expected 'Frames: <count>', found {}", quote(t)),
            ));
        }
        self.frames = match toks[1].parse::<usize>() {
            Ok(n) if toks[1].bytes().all(|b| b.is_ascii_digit()) => n,
            _ => {
                return Err(self.at(
                    l.line,
                    format!("frame count {} is not a whole number", quote(toks[1])),
                ))
            }
        };
        if self.frames == 0 {
            return Err(self.at(l.line, "'Frames: 0': the clip has no frames".into()));
        }
        self.frames_line = l.line;
        self.phase = Phase::FrameTime;
        Ok(())
    }

    /// `Frame Time: <seconds>`, in [`MIN_FRAME_TIME`]..=[`MAX_FRAME_TIME`]; the last header line, so this is also
    /// where a hierarchy without channels is rejected.
    fn frame_time(&self, l: &HeaderLine) -> Result<(), IoError> {
        let line = l.line;
        let toks: Vec<&str> = l.t.split_ascii_whitespace().collect();
        if toks.len() != 3 || toks[0] != "Frame" || toks[1] != "Time:" {
            return Err(self.at(
                line,
                format!("expected 'Frame Time: <seconds>', found {}", quote(l.t)),
            ));
        }
        let dt: f64 = toks[2].parse().map_err(|_| {
            self.at(
                line,
                format!("frame time {} is not a number", quote(toks[2])),
            )
        })?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(self.at(
                line,
                format!("frame time {} is not a positive number of seconds", toks[2]),
            ));
        }
        if dt < MIN_FRAME_TIME {
            return Err(self.at(
                line,
                format!("frame time {dt} s is below the {MIN_FRAME_TIME} s minimum"),
            ));
        }
        if dt > MAX_FRAME_TIME {
            return Err(self.at(
                line,
                format!("frame time {dt} s is above the {MAX_FRAME_TIME} s maximum (1 fps)"),
            ));
        }
        if self.num_channels == 0 {
            return Err(self.at(line, "the hierarchy has no channels to animate".into()));
        }
        Ok(())
    }

    /// The header, once `Frame Time:` is read; the frame lines start at byte `data_start`, line
    /// `data_line`.
    fn finish(self, data_start: usize, data_line: usize) -> Header {
        Header {
            joints: self.joints,
            layouts: self.layouts,
            slots: self.slots,
            num_channels: self.num_channels,
            frames: self.frames,
            frames_line: self.frames_line,
            data_start,
            data_line,
        }
    }

    /// The error for a file that ends before `Frame Time:`, at its `last` line: what was still
    /// expected, and for an open block, the line that opened it.
    fn ended(&self, last: usize) -> IoError {
        match self.phase {
            Phase::Start => IoError::parse(self.path, None, "empty file"),
            Phase::Root => self.at(last, "file ends after HIERARCHY: no ROOT joint".into()),
            Phase::Body => {
                let (what, opened) = self.innermost_open(last);
                self.at(
                    last,
                    format!("file ends inside the hierarchy: {what} (line {opened}) is not closed"),
                )
            }
            Phase::AfterBody => self.at(
                last,
                "file ends after the hierarchy: no MOTION section".into(),
            ),
            Phase::Frames => self.at(last, "file ends before the 'Frames:' line".into()),
            Phase::FrameTime => self.at(last, "file ends before the 'Frame Time:' line".into()),
        }
    }

    /// The innermost block not yet closed (one still waiting for its `{` first) and the line that
    /// opened it; `last` where there is none.
    fn innermost_open(&self, last: usize) -> (String, usize) {
        let joints = &self.joints;
        match (self.pending, self.stack.last()) {
            (Some((Block::Joint(j), l)), _) => (format!("joint {}", joints[j].name), l),
            (Some((Block::EndSite(j), l)), _) => {
                (format!("the End Site of joint {}", joints[j].name), l)
            }
            (None, Some(&Block::Joint(j))) => {
                (format!("joint {}", joints[j].name), self.open[j].line)
            }
            (None, Some(&Block::EndSite(j))) => (
                format!("the End Site of joint {}", joints[j].name),
                self.open[j].line,
            ),
            (None, None) => ("the hierarchy".to_string(), last),
        }
    }
}
