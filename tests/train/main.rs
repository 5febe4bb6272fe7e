//! Integration tests of `train`: data build, training stages, classifiers, metrics and the evaluation
//! report.
//! One binary per floor (each links candle and wgpu once); one module per topic.

mod augment;
mod bench;
mod classifier;
mod data_build;
mod eval_report;
mod manner_gate;
mod metrics_real;
mod optim;
mod stages;
mod style_eraser;
