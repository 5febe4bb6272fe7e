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
//!
//! Why bvh_anim stays beside the pre-pass: the pre-pass counts the frame values but does not convert
//! them, and bvh_anim's numbers (lexical's float syntax, the frame time cut to whole nanoseconds) are
//! what every clip read so far was built from. One parser would change what loads: lexical reads `e5`
//! as 0 where `str::parse` refuses it, and about a third of frame times with more than nine decimals
//! would land one f32 step away. Dropping bvh_anim is a deliberate format change, with a test for
//! those cases, not a refactor.
//!
//! `header.rs` is the pre-pass up to `Frame Time:`, `frames.rs` the frame lines (our count,
//! bvh_anim's numbers, the clip built from both), `write.rs` the writer.

mod fields;
mod frames;
mod header;
mod write;

pub use write::{check_writable, default_layout, to_string, write_file};

use super::IoError;
use crate::motion::{EulerOrder, Motion};
use std::borrow::Cow;
use std::io::Read;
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
/// Longest frame time accepted, in seconds (1 fps): a larger one is a broken file, and resampling it
/// to 30 fps would ask for 30 frames per frame.
pub const MAX_FRAME_TIME: f64 = 1.0;
/// Largest magnitude of an offset, a position (in the file's units) or an angle (degrees): 1e8 is
/// 1000 km in centimetres, beyond any capture, and larger values lose all precision in f32 and
/// overflow what is computed from them.
pub const MAX_MAGNITUDE: f32 = 1e8;

pub fn read_file(path: &Path) -> Result<BvhClip, IoError> {
    let meta = std::fs::metadata(path).map_err(|e| IoError::io(path, e))?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(too_big(path, meta.len()));
    }
    let mut bytes = Vec::new();
    open(path)?
        .read_to_end(&mut bytes)
        .map_err(|e| IoError::io(path, e))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(too_big(path, bytes.len() as u64));
    }
    parse(path, &bytes)
}

/// Longest line [`read_file_window`] reads (a frame line of [`MAX_JOINTS`] joints is under 100 KB).
const MAX_LINE_BYTES: u64 = 4 << 20;

/// `path` for reading at most one byte past [`MAX_FILE_BYTES`], refused at once when it does not start
/// as text (its first byte after whitespace is not printable ASCII): a device such as `/dev/full` has
/// no size and no end, and would otherwise fail only after gigabytes.
fn open(path: &Path) -> Result<std::io::BufReader<std::io::Take<std::fs::File>>, IoError> {
    use std::io::BufRead;
    let file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut r = std::io::BufReader::new(file.take(MAX_FILE_BYTES + 1));
    let head = r.fill_buf().map_err(|e| IoError::io(path, e))?;
    let head = head.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(head);
    if let Some(&b) = head.iter().find(|b| !b.is_ascii_whitespace()) {
        if !b.is_ascii_graphic() {
            return Err(IoError::parse(
                path,
                Some(1),
                format!("not a BVH file: it starts with the byte 0x{b:02x}, not text"),
            ));
        }
    }
    Ok(r)
}

/// One line of at most [`MAX_LINE_BYTES`]; 0 at the end of the file.
fn read_line(
    r: &mut impl std::io::BufRead,
    line: &mut String,
    path: &Path,
) -> Result<usize, IoError> {
    use std::io::BufRead;
    let n = r
        .take(MAX_LINE_BYTES)
        .read_line(line)
        .map_err(|e| IoError::io(path, e))?;
    if n as u64 == MAX_LINE_BYTES && !line.ends_with('\n') {
        return Err(IoError::invalid(
            path,
            format!("a line is longer than the {MAX_LINE_BYTES} byte limit"),
        ));
    }
    Ok(n)
}

/// The middle `seconds` of a BVH file (all of a shorter one), reading only those frame lines: a
/// style reference needs a window of its motion, and an hour-long capture then costs the window's
/// memory, not the file's. Anything unusual (no `Frames:` before `Frame Time:`, fewer lines than
/// claimed, a window that does not parse) is read whole by [`read_file`], whose errors name the
/// real line.
pub fn read_file_window(path: &Path, seconds: f32) -> Result<BvhClip, IoError> {
    const HEADER_LIMIT: usize = 4 << 20;
    let mut r = open(path)?;
    let (mut header, mut line) = (String::new(), String::new());
    let (mut claim, mut frame_time) = (None::<usize>, None::<f64>);
    loop {
        line.clear();
        if read_line(&mut r, &mut line, path)? == 0 {
            break;
        }
        let t = line.trim();
        if let Some(v) = t.strip_prefix("Frames:") {
            claim = v.trim().parse().ok();
            header.push_str("Frames: {FRAMES}\n");
            continue;
        }
        header.push_str(&line);
        if let Some(v) = t.strip_prefix("Frame Time:") {
            frame_time = v.trim().parse().ok();
            break;
        }
        if header.len() > HEADER_LIMIT {
            return read_file(path);
        }
    }
    let (Some(n), Some(ft)) = (claim, frame_time) else {
        return read_file(path);
    };
    // The clip's own rate, as the full read gives it, so the window is the one cut from that.
    let keep = (seconds * frames::snap_fps(ft)).ceil();
    if !(ft > 0.0 && keep.is_finite() && keep >= 1.0) || n as f32 <= keep {
        return read_file(path);
    }
    let keep = keep as usize;
    let start = (n - keep) / 2;
    let mut body = String::new();
    let mut i = 0;
    while i < start + keep {
        line.clear();
        if read_line(&mut r, &mut line, path)? == 0 {
            return read_file(path);
        }
        if line.trim().is_empty() {
            continue;
        }
        if i >= start {
            body.push_str(&line);
        }
        i += 1;
    }
    let text = header.replace("{FRAMES}", &keep.to_string()) + &body;
    parse(path, text.as_bytes()).or_else(|_| read_file(path))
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
    let header = header::scan_header(path, &text)?;
    frames::scan_frames(path, &text, &header)?;
    // Respelled header numbers move the offsets the header scan found: scan the new text again.
    let (text, header) = match frames::respell_long_values(path, &text, &header)? {
        Some(t) => {
            let h = header::scan_header(path, &t)?;
            (Cow::Owned(t), h)
        }
        None => (text, header),
    };
    let bvh = frames::run_bvh_anim(path, &text)?;
    frames::build(path, &text, header, &bvh)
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

/// Show a line in a message: trimmed and at most 40 characters.
fn quote(s: &str) -> String {
    let s = s.trim();
    if s.chars().count() > 40 {
        format!("'{}…'", s.chars().take(40).collect::<String>())
    } else {
        format!("'{s}'")
    }
}
