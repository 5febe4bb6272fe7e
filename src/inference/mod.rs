//! Networks and conditioning. Temporary: the inference branch owns this file; the merge combines both.

pub mod score;
pub mod text;
