//! Training-side work: data set checks and building, training stages, evaluation.

pub mod data_check;
