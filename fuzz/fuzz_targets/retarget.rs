//! Any bytes as a BVH reference: what `io::bvh::parse` accepts, `io::retarget::retarget` maps onto
//! the model's skeleton or refuses with an error, never panics, and what it returns is finite.
#![no_main]

use flexmogen::io::{bvh, retarget};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.bvh");
    if let Ok(clip) = bvh::parse(path, data) {
        if let Ok(out) = retarget::retarget(path, &clip.motion) {
            let m = &out.motion;
            assert!(
                m.translations.iter().all(|t| t.is_finite())
                    && m.rotations.iter().all(|q| q.is_finite()),
                "retargeted motion not finite"
            );
        }
    }
});
