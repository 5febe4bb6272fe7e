//! Integration tests of `viewport`: camera, scene and playback.
//! One binary per floor (each links candle and wgpu once); one module per topic.

mod camera;
mod playback;
mod scene;
