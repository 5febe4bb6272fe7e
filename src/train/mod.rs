//! Training-side work: data set checks and building, training stages, evaluation.

pub mod augment;
pub mod batch;
pub mod bench;
pub mod captions;
pub mod classifier;
pub mod data_build;
pub mod data_check;
pub mod erase;
pub mod eval;
pub mod foot_loss;
pub mod manner_gate;
pub mod manner_judge;
pub mod metrics;
pub mod motion_quality;
pub mod optim;
pub mod runner;
pub mod stages;
pub mod vocabulary;
