//! Named frames on the ruler: add, rename, move and remove, each one undo step.

use super::{EditError, Result};
use crate::timeline::{Marker, Timeline};

/// Longest marker name kept (characters); longer names are cut.
pub const MAX_MARKER_NAME: usize = 80;

fn clean(name: String) -> String {
    let name = name.trim();
    let name = if name.is_empty() { "Marker" } else { name };
    name.chars().take(MAX_MARKER_NAME).collect()
}

impl Timeline {
    fn marker_index(&self, frame: u32) -> Result<usize> {
        self.markers
            .binary_search_by_key(&frame, |m| m.frame)
            .map_err(|_| EditError::NoMarker(frame))
    }

    pub(super) fn edit_add_marker(&mut self, frame: u32, name: String) -> Result<()> {
        if frame > self.frames {
            return Err(EditError::Invalid(format!(
                "marker at frame {frame} past the end ({} frames)",
                self.frames
            )));
        }
        match self.markers.binary_search_by_key(&frame, |m| m.frame) {
            Ok(_) => Err(EditError::MarkerThere(frame)),
            Err(i) => {
                let name = clean(name);
                self.markers.insert(i, Marker { frame, name });
                Ok(())
            }
        }
    }

    pub(super) fn edit_remove_marker(&mut self, frame: u32) -> Result<()> {
        let i = self.marker_index(frame)?;
        self.markers.remove(i);
        Ok(())
    }

    pub(super) fn edit_rename_marker(&mut self, frame: u32, name: String) -> Result<()> {
        let i = self.marker_index(frame)?;
        self.markers[i].name = clean(name);
        Ok(())
    }

    pub(super) fn edit_move_marker(&mut self, from: u32, to: u32) -> Result<()> {
        let i = self.marker_index(from)?;
        let to = to.min(self.frames);
        if to == from {
            return Ok(());
        }
        if self.markers.iter().any(|m| m.frame == to) {
            return Err(EditError::MarkerThere(to));
        }
        let m = self.markers.remove(i);
        let j = self.markers.partition_point(|n| n.frame < to);
        self.markers.insert(j, Marker { frame: to, ..m });
        Ok(())
    }

    /// The first marker after `frame`, and the last before it: where next/previous marker jump.
    pub fn marker_after(&self, frame: u32) -> Option<&Marker> {
        self.markers.iter().find(|m| m.frame > frame)
    }

    pub fn marker_before(&self, frame: u32) -> Option<&Marker> {
        self.markers.iter().rev().find(|m| m.frame < frame)
    }
}
