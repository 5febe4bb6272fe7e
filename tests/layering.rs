//! The floors of DESIGN.md's layout point only down: a module under `src/` names only modules of lower
//! floors (and itself), in code and in doc links alike. Plain `//` comments are not read.

use std::path::Path;

/// Floor of each top module; the same floor may not import each other either.
/// DESIGN.md's table, its numbers.
const FLOORS: &[(&str, u32)] = &[
    ("motion", 1),
    ("io", 2),
    ("model", 3),
    ("inference", 4),
    ("timeline", 5),
    ("viewport", 6),
    ("train", 6),
    ("app", 7),
    // The binary's command line (`flexmogen::…` paths; nothing in the library names it).
    ("cli", 8),
];

fn floor(m: &str) -> Option<u32> {
    FLOORS.iter().find(|(n, _)| *n == m).map(|&(_, f)| f)
}

/// Every `crate::NAME` a line names, grouped imports (`crate::{a::x, b}`) included.
fn named_modules(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = line;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let head: String = item
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                out.push(head);
            }
        } else {
            out.push(
                rest.chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect(),
            );
        }
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// `(file:line, from, to)` for every import from the same or a higher floor.
fn upward_imports(src: &Path) -> Vec<(String, String, String)> {
    let mut bad = Vec::new();
    for &(module, f) in FLOORS {
        let mut files = Vec::new();
        rust_files(&src.join(module), &mut files);
        for file in files {
            let text = std::fs::read_to_string(&file).unwrap();
            for (n, line) in text.lines().enumerate() {
                let code = line.trim_start();
                let doc = code.starts_with("///") || code.starts_with("//!");
                if code.starts_with("//") && !doc {
                    continue;
                }
                let code = if doc {
                    code
                } else {
                    code.split(" //").next().unwrap_or(code)
                };
                for to in named_modules(code) {
                    if to != module && floor(&to).is_some_and(|g| g >= f) {
                        bad.push((
                            format!("{}:{}", file.display(), n + 1),
                            module.to_string(),
                            to,
                        ));
                    }
                }
            }
        }
    }
    bad
}

#[test]
fn no_module_imports_from_its_own_floor_or_above() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let bad = upward_imports(&src);
    assert!(
        bad.is_empty(),
        "imports that point up or sideways:\n{}",
        bad.iter()
            .map(|(at, from, to)| format!("  {at}: {from} → {to}"))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn every_top_module_has_a_floor() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            assert!(floor(&name).is_some(), "src/{name} has no floor in FLOORS");
        }
    }
}

#[test]
fn the_check_sees_grouped_and_inline_imports() {
    assert_eq!(
        named_modules("use crate::{io::bvh, motion::Motion};"),
        ["io", "motion"]
    );
    assert_eq!(
        named_modules("let x = crate::app::run(crate::timeline::X);"),
        ["app", "timeline"]
    );
}
