//! Any bytes as a project file: `timeline::project::from_json` returns a timeline or an error, never
//! panics. What it accepts must write back and read again to the same timeline.
#![no_main]

use flexmogen::timeline::project;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("/fuzz/project.json");
    if let Ok(tl) = project::from_json(text, path) {
        let again = project::from_json(&project::to_json(&tl, path), path);
        match again {
            Ok(t2) => assert_eq!(t2, tl, "a saved project reads back changed"),
            Err(e) => panic!("a saved project does not read back: {e}"),
        }
    }
});
