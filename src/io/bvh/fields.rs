//! One header line's contents, each read the way bvh_anim reads it too: a joint name, an `OFFSET`,
//! a `CHANNELS` list.

use super::{quote, JointChannels};
use crate::io::IoError;
use crate::motion::EulerOrder;
use glam::Vec3;
use std::collections::HashMap;
use std::path::Path;

/// Motion-value slots of one joint's channels, as indices into a frame line.
#[derive(Clone, Debug, Default)]
pub(super) struct Slots {
    pub(super) rot: Option<[usize; 3]>,
    pub(super) pos: Option<[usize; 3]>,
}

/// The rest of a line after its first token.
pub(super) fn rest_after<'a>(t: &'a str, kw: &str) -> &'a str {
    t[kw.len()..].trim()
}

/// A joint name both we and bvh_anim can read (bvh_anim takes the first word, splitting on `:` too).
pub(super) fn check_name<'a>(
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

/// `OFFSET x y z`: exactly three finite numbers.
pub(super) fn parse_offset(path: &Path, line: usize, t: &str) -> Result<Vec3, IoError> {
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
            Ok(x) if x.abs() <= super::MAX_MAGNITUDE => x,
            Ok(x) if x.is_finite() => {
                return Err(IoError::parse(
                    path,
                    Some(line),
                    format!(
                        "OFFSET value {} is larger than the {:e} limit",
                        quote(s),
                        super::MAX_MAGNITUDE
                    ),
                ))
            }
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
pub(super) fn parse_channels(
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
