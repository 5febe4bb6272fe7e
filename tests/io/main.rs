//! Integration tests of `io`: BVH reading and writing, retargeting and glTF export on the fixtures.
//! One binary per floor (each links candle and wgpu once); one module per topic.

mod blender_import;
mod bvh_malformed;
mod bvh_proptest;
mod bvh_roundtrip;
mod bvh_speed;
mod bvh_variants;
mod gltf_export;
mod gltf_readback;
mod retarget_bandai;
mod retarget_cmu;
mod retarget_onto;
mod retarget_synthetic;
