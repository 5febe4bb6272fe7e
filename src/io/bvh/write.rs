//! BVH writing: the text for a clip, the checks that it reads back the same, and the atomic write.

use super::{JointChannels, MAX_DEPTH, MAX_JOINTS, MIN_FRAME_TIME};
use crate::io::IoError;
use crate::motion::{EulerOrder, Motion, Skeleton};
use glam::Vec3;
use std::fmt::Write as _;
use std::path::Path;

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

/// Every joint's name as written ([`bvh_name`]), made unique: readers refuse a name used twice, and
/// two names can become one once spelled for BVH ("T J21" and "T_J21"). Names that need no change
/// keep it; a respelled one that is taken gets the first free `_2`, `_3`, ….
fn written_names(sk: &crate::motion::Skeleton) -> Vec<String> {
    let mut used = std::collections::HashSet::new();
    let mut names: Vec<Option<String>> = sk
        .joints
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let n = bvh_name(&joint.name, j);
            (n == joint.name && used.insert(n.clone())).then_some(n)
        })
        .collect();
    for (j, name) in names.iter_mut().enumerate() {
        if name.is_none() {
            let base = bvh_name(&sk.joints[j].name, j);
            let mut n = base.clone();
            let mut k = 2;
            while !used.insert(n.clone()) {
                n = format!("{base}_{k}");
                k += 1;
            }
            *name = Some(n);
        }
    }
    names.into_iter().flatten().collect()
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
    let names = written_names(sk);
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
                let _ = writeln!(s, "{ind}{kw} {}", names[j]);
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
    let names = written_names(sk);
    for (j, joint) in sk.joints.iter().enumerate() {
        depth[j] = joint.parent.map_or(1, |p| depth[p] + 1);
        if depth[j] > MAX_DEPTH {
            return bad(format!("joints nested deeper than {MAX_DEPTH} levels"));
        }
        let name = &names[j];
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
    crate::io::write_atomic(path, to_string(motion, layout).as_bytes())
}
