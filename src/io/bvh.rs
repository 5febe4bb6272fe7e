//! BVH read and write. Parsing goes through bvh_anim, after a pre-check of the text that rejects
//! what bvh_anim would panic on or allocate without bound for.

use super::IoError;
use crate::motion::{EulerOrder, Joint, Motion, Skeleton};
use bvh_anim::ChannelType;
use glam::Vec3;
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

/// Biggest file we read: a 2 GB claim must not turn into a 2 GB allocation.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

pub fn read_file(path: &Path) -> Result<BvhClip, IoError> {
    let meta = std::fs::metadata(path).map_err(|e| IoError::io(path, e))?;
    if meta.len() > MAX_FILE_BYTES {
        return Err(IoError::invalid(
            path,
            format!(
                "file is {} bytes, more than the {} byte limit",
                meta.len(),
                MAX_FILE_BYTES
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    parse(path, &bytes)
}

/// Parse BVH text; `path` only names the source in errors.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<BvhClip, IoError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        IoError::parse(path, Some(line), "not UTF-8 text")
    })?;
    precheck(path, text)?;
    let parsed = std::panic::catch_unwind(|| bvh_anim::from_str(text));
    let bvh = match parsed {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => return Err(IoError::parse(path, e.line(), e.to_string())),
        Err(_) => {
            return Err(IoError::parse(
                path,
                None,
                "malformed BVH (the parser gave up)",
            ))
        }
    };
    convert(path, &bvh)
}

/// Structural checks bvh_anim does not make (or panics on).
fn precheck(path: &Path, text: &str) -> Result<(), IoError> {
    let mut hierarchies = 0;
    let mut roots = 0;
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("HIERARCHY") => {
                hierarchies += 1;
                if hierarchies > 1 {
                    return Err(IoError::parse(
                        path,
                        Some(i + 1),
                        "a second HIERARCHY section",
                    ));
                }
            }
            Some("ROOT") => {
                roots += 1;
                if roots > 1 {
                    return Err(IoError::parse(
                        path,
                        Some(i + 1),
                        "a second ROOT: only one skeleton per file is supported",
                    ));
                }
                if words.next().is_none() {
                    return Err(IoError::parse(path, Some(i + 1), "ROOT has no name"));
                }
            }
            Some("JOINT") if words.next().is_none() => {
                return Err(IoError::parse(path, Some(i + 1), "JOINT has no name"));
            }
            Some("MOTION") => break,
            _ => {}
        }
    }
    if hierarchies == 0 {
        return Err(IoError::parse(path, None, "no HIERARCHY section"));
    }
    if roots == 0 {
        return Err(IoError::parse(path, None, "no ROOT joint"));
    }
    Ok(())
}

fn convert(path: &Path, bvh: &bvh_anim::Bvh) -> Result<BvhClip, IoError> {
    let mut joints = Vec::new();
    let mut layouts = Vec::new();
    let mut channels_of = Vec::new();
    for j in bvh.joints() {
        let d = j.data();
        let name = d.name().to_string();
        let off = d.offset();
        let offset = Vec3::new(off.x, off.y, off.z);
        let mut rot_axes = Vec::new();
        let mut pos = [None; 3];
        for c in d.channels() {
            match c.channel_type() {
                ChannelType::RotationX => rot_axes.push(0),
                ChannelType::RotationY => rot_axes.push(1),
                ChannelType::RotationZ => rot_axes.push(2),
                ChannelType::PositionX => pos[0] = Some(c.motion_index()),
                ChannelType::PositionY => pos[1] = Some(c.motion_index()),
                ChannelType::PositionZ => pos[2] = Some(c.motion_index()),
            }
        }
        let rot_idx: Vec<usize> = d
            .channels()
            .iter()
            .filter(|c| c.channel_type().is_rotation())
            .map(|c| c.motion_index())
            .collect();
        let order = match rot_axes.len() {
            0 => EulerOrder::ZXY,
            3 => {
                EulerOrder::from_axes([rot_axes[0], rot_axes[1], rot_axes[2]]).ok_or_else(|| {
                    IoError::invalid(
                        path,
                        format!("joint {name}: repeated rotation axis in its CHANNELS"),
                    )
                })?
            }
            n => {
                return Err(IoError::invalid(
                    path,
                    format!("joint {name}: {n} rotation channels (0 or 3 supported)"),
                ))
            }
        };
        let npos = pos.iter().filter(|p| p.is_some()).count();
        if npos != 0 && npos != 3 {
            return Err(IoError::invalid(
                path,
                format!("joint {name}: {npos} position channels (0 or 3 supported)"),
            ));
        }
        let end_site = d.end_site().map(|e| Vec3::new(e.x, e.y, e.z));
        joints.push(Joint {
            name,
            parent: d.parent_index(),
            offset,
            end_site,
        });
        layouts.push(JointChannels {
            has_position: npos == 3,
            order,
        });
        channels_of.push((rot_idx, pos));
    }
    let skeleton = Skeleton { joints };
    if !skeleton.is_topologically_ordered() {
        return Err(IoError::invalid(
            path,
            "joint hierarchy is not in parent-before-child order",
        ));
    }
    let frame_time = bvh.frame_time().as_secs_f64();
    if !(frame_time.is_finite() && frame_time > 1e-5) {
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
    let frames: Vec<&bvh_anim::Frame> = bvh.frames().collect();
    if frames.is_empty() {
        return Err(IoError::invalid(path, "the clip has zero frames"));
    }
    let mut motion = Motion::rest(skeleton, fps, frames.len());
    for (f, frame) in frames.iter().enumerate() {
        let values = frame.as_slice();
        if let Some(bad) = values.iter().position(|v| !v.is_finite()) {
            return Err(IoError::invalid(
                path,
                format!("frame {f}: motion value {bad} is not a finite number"),
            ));
        }
        for (j, (rot_idx, pos)) in channels_of.iter().enumerate() {
            if rot_idx.len() == 3 {
                let deg = [values[rot_idx[0]], values[rot_idx[1]], values[rot_idx[2]]];
                motion.rotations_mut(f)[j] = layouts[j].order.to_quat(deg);
            }
            if let [Some(x), Some(y), Some(z)] = *pos {
                motion.translations_mut(f)[j] = Vec3::new(values[x], values[y], values[z]);
            }
        }
    }
    Ok(BvhClip {
        motion,
        channels: layouts,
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

/// BVH text for a clip (6 significant figures, tabs, LF).
pub fn to_string(motion: &Motion, layout: &[JointChannels]) -> String {
    use std::fmt::Write;
    let sk = &motion.skeleton;
    let mut s = String::from("HIERARCHY\n");
    fn write_joint(
        s: &mut String,
        sk: &Skeleton,
        layout: &[JointChannels],
        j: usize,
        depth: usize,
    ) {
        let ind = "\t".repeat(depth);
        let joint = &sk.joints[j];
        let kw = if joint.parent.is_none() {
            "ROOT"
        } else {
            "JOINT"
        };
        let _ = writeln!(s, "{ind}{kw} {}", joint.name);
        let _ = writeln!(s, "{ind}{{");
        let o = joint.offset;
        let _ = writeln!(
            s,
            "{ind}\tOFFSET {} {} {}",
            fmt_num(o.x),
            fmt_num(o.y),
            fmt_num(o.z)
        );
        let l = &layout[j];
        let rot = l.order.channel_names().join(" ");
        if l.has_position {
            let _ = writeln!(s, "{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot}");
        } else {
            let _ = writeln!(s, "{ind}\tCHANNELS 3 {rot}");
        }
        let kids: Vec<usize> = sk.children(j).collect();
        for &c in &kids {
            write_joint(s, sk, layout, c, depth + 1);
        }
        if kids.is_empty() {
            let e = joint.end_site.unwrap_or(Vec3::ZERO);
            let _ = writeln!(
                s,
                "{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {} {} {}\n{ind}\t}}",
                fmt_num(e.x),
                fmt_num(e.y),
                fmt_num(e.z)
            );
        }
        let _ = writeln!(s, "{ind}}}");
    }
    // DFS order of the written hierarchy; motion values must follow the same order.
    let mut order = Vec::new();
    fn dfs(sk: &Skeleton, j: usize, out: &mut Vec<usize>) {
        out.push(j);
        for c in sk.children(j) {
            dfs(sk, c, out);
        }
    }
    if !sk.is_empty() {
        write_joint(&mut s, sk, layout, 0, 0);
        dfs(sk, 0, &mut order);
    }
    let _ = writeln!(
        s,
        "MOTION\nFrames: {}\nFrame Time: {:.7}",
        motion.num_frames(),
        1.0 / motion.fps
    );
    for f in 0..motion.num_frames() {
        let mut first = true;
        for &j in &order {
            let l = &layout[j];
            let mut vals: Vec<f32> = Vec::with_capacity(6);
            if l.has_position {
                let t = motion.translations(f)[j];
                vals.extend([t.x, t.y, t.z]);
            }
            vals.extend(l.order.from_quat(motion.rotations(f)[j]));
            for v in vals {
                if !first {
                    s.push(' ');
                }
                first = false;
                s.push_str(&fmt_num(v));
            }
        }
        s.push('\n');
    }
    s
}

fn fmt_num(v: f32) -> String {
    // Fixed 6 decimals: centimetres to 1e-6 and degrees to 1e-6 survive the round trip.
    let v = if v == 0.0 { 0.0 } else { v };
    format!("{v:.6}")
}

/// Write atomically (temp file in the same folder, then rename).
pub fn write_file(path: &Path, motion: &Motion, layout: &[JointChannels]) -> Result<(), IoError> {
    super::write_atomic(path, to_string(motion, layout).as_bytes())
}
