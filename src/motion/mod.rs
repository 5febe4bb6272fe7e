//! Skeletons, poses and everything computed from them. No I/O and no UI: the rest of the crate
//! (io, inference, train, viewport) speaks these types.

pub mod clip;
pub mod euler;
pub mod features;
pub mod fk;
pub mod foot_lock;
pub mod mirror;
pub mod rig;
pub mod skeleton;
pub mod splice;

/// Frames per second of every motion the model reads and writes: the data set's rate, the
/// timeline's, the retargeter's output and the generator's.
pub const FPS: u32 = 30;

/// Longest motion any entry point makes or reads: one hour at [`FPS`] (the timeline, the command
/// line's `--frames`, a reference after resampling). Guards against absurd input, not real use.
pub const MAX_FRAMES: u32 = FPS * 60 * 60;

pub use clip::Motion;
pub use euler::EulerOrder;
pub use skeleton::{Joint, Skeleton};
