//! Any bytes: `io::bvh::parse` returns Ok or Err, never panics, and never answers through its
//! catch_unwind fallback. What it accepts must write back and read again.
#![no_main]

use flexmogen::io::bvh;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    match bvh::parse(Path::new("fuzz.bvh"), data) {
        Ok(clip) => {
            let text = bvh::to_string(&clip.motion, &clip.channels);
            let again = bvh::parse(Path::new("again.bvh"), text.as_bytes());
            assert!(again.is_ok(), "written text does not read back: {:?}", again.err());
        }
        Err(e) => assert!(!e.to_string().contains("gave up"), "bvh_anim panicked: {e}"),
    }
});
