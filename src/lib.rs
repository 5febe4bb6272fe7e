//! FlexMoGen Studio: text- and style-driven character motion authoring.

pub mod io;
pub mod motion;
pub mod train;
pub mod viewport;
