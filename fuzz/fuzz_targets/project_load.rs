//! Any bytes as a project file: `timeline::project::from_json` returns a timeline or an error, never
//! panics. What it accepts must write back, read again, and write the same file again (references
//! are kept as written on load and normalized on save, so the first save may respell a path).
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
        let saved = project::to_json(&tl, path);
        match project::from_json(&saved, path) {
            Ok(t2) => assert_eq!(project::to_json(&t2, path), saved, "a saved project changes when saved again"),
            Err(e) => panic!("a saved project does not read back: {e}"),
        }
    }
});
