//! The timeline document model: tracks of text and style clips on integer frames, edit commands with
//! undo/redo, compilation into condition intervals, and project files. No UI types: the widget reads a
//! [`Timeline`] and sends [`Edit`]s through an [`Editor`]; view state lives in [`TimelineView`].
//!
//! Frames are integers at 30 fps and intervals are `[start, end)`. The rule for overlaps is in
//! [`edit`]; mute/solo and layering rules are on [`Timeline::compile`].

mod compile;
mod document;
pub mod edit;
mod history;
mod job;
mod paths;
pub mod project;
mod snap;
mod view;

pub use compile::{changed_range, CompiledTimeline, StyleInterval, TextInterval};
pub use document::{
    ClipId, ClipRef, LaneId, Marker, PartLanes, StyleClip, StyleTrack, TextClip, TextTrack,
    Timeline,
};
pub use edit::{Applied, CopiedClip, Edit, EditError};
pub use history::{Editor, DEFAULT_HISTORY};
pub use paths::relative_to;
pub use project::ProjectError;
pub use snap::{snap, snap_delta, SnapSettings};
pub use view::TimelineView;

pub use crate::motion::rig::BodyPart;

/// Shortest clip: one latent token (4 frames). A shorter clip could fall between the frames a token is
/// conditioned on and have no effect at all, which would be confusing.
pub const MIN_CLIP_FRAMES: u32 = 4;

/// Longest timeline: the crate-wide limit of one hour.
pub use crate::motion::MAX_FRAMES;

/// Longest cross-fade between two clips, in frames (10 s).
pub const MAX_BLEND: u32 = 300;

/// Style strength range (0 = no style, 1 = the code as encoded, above exaggerates).
pub const MAX_STRENGTH: f32 = 2.0;
