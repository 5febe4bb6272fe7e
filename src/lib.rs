//! FlexMoGen Studio: text- and style-driven character motion authoring.

pub mod app;
pub mod inference;
pub mod io;
pub mod motion;
pub mod timeline;
pub mod train;
pub mod viewport;
