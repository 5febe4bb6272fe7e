//! Integration tests of `timeline`: edits, project files and their properties.
//! One binary per floor (each links candle and wgpu once); one module per topic.

mod edits;
mod project;
mod props;
