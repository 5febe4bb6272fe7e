//! Integration tests of `inference`: sampling, the Score compiler and the generation worker.
//! One binary per floor (each links candle and wgpu once); one module per topic.

#[allow(dead_code)]
#[path = "../common/mod.rs"]
mod common;

mod diffusion;
mod score;
mod worker;
