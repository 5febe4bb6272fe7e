//! Integration tests of `app`: the app's UI, generation backends and export, and the command line.
//! One binary per floor (each links candle and wgpu once); one module per topic.

#[allow(dead_code)]
#[path = "../common/mod.rs"]
mod common;

mod cli_generate;
mod cli_inspect;
mod export;
mod files;
mod generation;
mod model_info;
mod timeline;
mod worker_backend;
