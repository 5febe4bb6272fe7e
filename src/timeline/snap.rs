//! Snapping: pure functions the widget calls before sending an edit, so the document never knows about
//! pixels. The threshold is in frames (the widget converts its pixel radius with the zoom).

use super::document::{ClipId, Timeline};

/// Snapping toggle and radius, kept in view state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SnapSettings {
    pub enabled: bool,
    /// Radius in frames.
    pub threshold: u32,
    /// A grid to snap to as well, every `grid` frames (the frame rate: whole seconds); 0 for none.
    /// Every whole frame is a target anyway (positions are frames).
    pub grid: u32,
}

impl Default for SnapSettings {
    fn default() -> Self {
        SnapSettings {
            enabled: true,
            threshold: 4,
            grid: 0,
        }
    }
}

impl SnapSettings {
    /// [`snap`] when enabled (to `targets` and the grid), `frame` unchanged otherwise.
    pub fn snap(&self, frame: i64, targets: &[u32]) -> i64 {
        if self.enabled {
            snap(frame, &self.with_grid(targets, &[frame]), self.threshold)
        } else {
            frame
        }
    }

    /// [`snap_delta`] when enabled (to `targets` and the grid), `delta` unchanged otherwise.
    pub fn snap_delta(&self, edges: &[u32], delta: i64, targets: &[u32]) -> i64 {
        if self.enabled {
            let moved: Vec<i64> = edges.iter().map(|&e| i64::from(e) + delta).collect();
            snap_delta(
                edges,
                delta,
                &self.with_grid(targets, &moved),
                self.threshold,
            )
        } else {
            delta
        }
    }

    /// `targets` and the grid lines nearest each of `near`.
    fn with_grid(&self, targets: &[u32], near: &[i64]) -> Vec<u32> {
        let mut v = targets.to_vec();
        if self.grid > 0 {
            let g = i64::from(self.grid);
            for &f in near {
                let below = f.div_euclid(g) * g;
                v.extend(
                    [below, below + g]
                        .into_iter()
                        .filter_map(|x| u32::try_from(x).ok()),
                );
            }
        }
        v
    }
}

/// The nearest target within `threshold` frames of `frame`, else `frame`. Ties go to the smaller target,
/// so the result never depends on the order of `targets`.
pub fn snap(frame: i64, targets: &[u32], threshold: u32) -> i64 {
    best(targets.iter().map(|&t| i64::from(t) - frame), threshold).map_or(frame, |off| frame + off)
}

/// Snap a dragged group: `edges` are the group's clip edges before the drag, `delta` the raw drag. The
/// delta is adjusted so the edge that lands nearest a target (within `threshold`) lands on it.
pub fn snap_delta(edges: &[u32], delta: i64, targets: &[u32], threshold: u32) -> i64 {
    let offsets = edges.iter().flat_map(|&e| {
        targets
            .iter()
            .map(move |&t| i64::from(t) - (i64::from(e) + delta))
    });
    best(offsets, threshold).map_or(delta, |off| delta + off)
}

/// Smallest |offset| within the threshold; ties to the more negative offset (the smaller target).
fn best(offsets: impl Iterator<Item = i64>, threshold: u32) -> Option<i64> {
    offsets
        .filter(|o| o.unsigned_abs() <= u64::from(threshold))
        .min_by_key(|&o| (o.unsigned_abs(), o))
}

impl Timeline {
    /// Snap targets: timeline ends, loop edges, every clip edge except those of `exclude` (the clips being
    /// dragged), and the playhead if given. Sorted and deduplicated.
    pub fn snap_targets(&self, exclude: &[ClipId], playhead: Option<u32>) -> Vec<u32> {
        let mut v = vec![0, self.frames];
        if let Some((s, e)) = self.loop_region {
            v.extend([s, e]);
        }
        v.extend(playhead);
        v.extend(self.markers.iter().map(|m| m.frame));
        for lane in self.lanes() {
            for c in self.lane_clips(lane) {
                if !exclude.contains(&c.id()) {
                    v.extend([c.start(), c.end()]);
                }
            }
        }
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Start and end frames of the given clips (what [`snap_delta`] snaps when they are dragged).
    pub fn clip_edges(&self, ids: &[ClipId]) -> Vec<u32> {
        ids.iter()
            .filter_map(|&id| self.clip(id))
            .flat_map(|(_, c)| [c.start(), c.end()])
            .collect()
    }
}
