//! Integration tests of `motion`: the feature vector and the foot-contact cleanup.
//! One binary per floor (each links candle and wgpu once); one module per topic.

mod features;
mod foot_lock;
