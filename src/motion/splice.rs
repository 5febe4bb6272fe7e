//! Locked frames of a take: after the rest regenerates, the locked frames are copied back exactly,
//! and the regenerated stretches between them are shifted on the floor so they join the locked ones
//! without a jump. The shift ramps linearly across each free stretch: from the offset at the lock
//! before it (or none at the start) to the offset at the lock after it (or stays, to the end).
//! Only the root's horizontal position is corrected, not its heading.

use std::ops::Range;

use glam::Vec3;

use super::Motion;

/// `ranges` sorted and merged where they overlap or touch, empty ones dropped.
pub fn merge_ranges(ranges: impl IntoIterator<Item = Range<usize>>) -> Vec<Range<usize>> {
    let mut v: Vec<Range<usize>> = ranges.into_iter().filter(|r| !r.is_empty()).collect();
    v.sort_by_key(|r| r.start);
    let mut out: Vec<Range<usize>> = Vec::with_capacity(v.len());
    for r in v {
        match out.last_mut() {
            Some(last) if r.start <= last.end => last.end = last.end.max(r.end),
            _ => out.push(r),
        }
    }
    out
}

/// Keeps `old`'s frames in `locks` (sorted, disjoint, within both clips) in `new`.
pub fn keep_locked(new: &mut Motion, old: &Motion, locks: &[Range<usize>]) {
    let n = new.num_frames().min(old.num_frames());
    let locks: Vec<Range<usize>> = locks
        .iter()
        .map(|r| r.start.min(n)..r.end.min(n))
        .filter(|r| !r.is_empty())
        .collect();
    if locks.is_empty() || new.num_joints() != old.num_joints() {
        return;
    }
    let root = |m: &Motion, f: usize| m.translations(f)[0];
    let flat = |v: Vec3| Vec3::new(v.x, 0.0, v.z);
    // Offsets old − new at each lock's first and last frame, before anything is copied.
    let at_start: Vec<Vec3> = locks
        .iter()
        .map(|r| flat(root(old, r.start) - root(new, r.start)))
        .collect();
    let at_end: Vec<Vec3> = locks
        .iter()
        .map(|r| flat(root(old, r.end - 1) - root(new, r.end - 1)))
        .collect();
    // Free stretches: before the first lock, between locks, after the last.
    let mut from = 0;
    let mut left = Vec3::ZERO;
    for (i, r) in locks.iter().enumerate() {
        shift(new, from..r.start, left, at_start[i]);
        from = r.end;
        left = at_end[i];
    }
    shift(new, from..new.num_frames(), left, left);
    for r in &locks {
        for f in r.clone() {
            new.rotations_mut(f).copy_from_slice(old.rotations(f));
            new.translations_mut(f).copy_from_slice(old.translations(f));
        }
    }
}

/// Moves the root over `frames` by an offset ramping from `a` to `b`.
fn shift(m: &mut Motion, frames: Range<usize>, a: Vec3, b: Vec3) {
    let len = frames.len();
    for (i, f) in frames.enumerate() {
        let t = if len > 1 {
            (i + 1) as f32 / len as f32
        } else {
            1.0
        };
        m.translations_mut(f)[0] += a.lerp(b, t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::rig;
    use glam::Quat;

    #[test]
    fn ranges_merge_where_they_touch_or_overlap() {
        let got = merge_ranges([8..12, 0..4, 3..6, 12..14, 20..20, 16..18]);
        assert_eq!(got, vec![0..6, 8..14, 16..18]);
    }

    #[test]
    fn locked_frames_come_back_exactly_and_the_rest_joins_them() {
        let sk = rig::skeleton();
        let mut old = Motion::rest(sk.clone(), 30.0, 100);
        let mut new = Motion::rest(sk, 30.0, 100);
        for f in 0..100 {
            old.translations_mut(f)[0] = Vec3::new(f as f32 * 0.01, 0.9, 0.0);
            old.rotations_mut(f)[3] = Quat::from_rotation_x(f as f32 * 0.01);
            // The regenerated take walks elsewhere.
            new.translations_mut(f)[0] = Vec3::new(f as f32 * 0.02, 0.9, 0.5);
        }
        let before = new.clone();
        let locks: Vec<Range<usize>> = std::iter::once(40..60).collect();
        keep_locked(&mut new, &old, &locks);
        for f in 40..60 {
            assert_eq!(new.rotations(f), old.rotations(f));
            assert_eq!(new.translations(f), old.translations(f));
        }
        // Joined: the frames beside the lock sit next to it, not where the regenerated take was.
        let step = |a: usize, b: usize| (new.translations(a)[0] - new.translations(b)[0]).length();
        assert!(step(39, 40) < 0.05, "{}", step(39, 40));
        assert!(step(60, 59) < 0.05, "{}", step(60, 59));
        // Its own shape (and height) is kept: only the floor position moves.
        assert_eq!(new.rotations(10), before.rotations(10));
        assert_eq!(new.translations(80)[0].y, 0.9);
    }
}
