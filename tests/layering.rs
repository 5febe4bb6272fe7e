//! The floors of DESIGN.md's layout point only down: a module under `src/` names only modules of lower
//! floors (and itself), in code and in doc links alike, and the modules inside one top module form no
//! cycle (`app::commands` may name `app::file_browser` or the other way, not both). Plain `//` and
//! `/* */` comments and string literals are not read; a path's `{…}` groups are followed to any depth
//! and across lines.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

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

/// The text with plain comments and string and char literals blanked (newlines kept, so offsets
/// keep their line numbers); doc comments stay, since their links name modules too.
fn code_of(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    let blank = |out: &mut String, s: &str| {
        out.extend(s.chars().map(|c| if c == '\n' { '\n' } else { ' ' }));
    };
    while i < b.len() {
        let rest = &text[i..];
        if rest.starts_with("///") || rest.starts_with("//!") {
            let end = rest.find('\n').unwrap_or(rest.len());
            out.push_str(&rest[..end]);
            i += end;
        } else if rest.starts_with("//") {
            let end = rest.find('\n').unwrap_or(rest.len());
            blank(&mut out, &rest[..end]);
            i += end;
        } else if let Some(body) = rest.strip_prefix("/*") {
            let end = body.find("*/").map_or(rest.len(), |e| e + 4);
            blank(&mut out, &rest[..end]);
            i += end;
        } else if let Some(hashes) = raw_string_start(rest) {
            let close = format!("\"{}", "#".repeat(hashes));
            let body = 2 + hashes;
            let end = rest[body..]
                .find(&close)
                .map_or(rest.len(), |e| body + e + close.len());
            blank(&mut out, &rest[..end]);
            i += end;
        } else if rest.starts_with('"') {
            let mut j = 1;
            while j < rest.len() && rest.as_bytes()[j] != b'"' {
                j += if rest.as_bytes()[j] == b'\\' { 2 } else { 1 };
            }
            let end = (j + 1).min(rest.len());
            blank(&mut out, &rest[..end]);
            i += end;
        } else if let Some(len) = char_literal_len(rest) {
            blank(&mut out, &rest[..len]);
            i += len;
        } else {
            let c = rest.chars().next().unwrap();
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

/// `r"…"` or `r#"…"#` (also `br…`) at the start: the number of `#`s.
fn raw_string_start(s: &str) -> Option<usize> {
    let s = s.strip_prefix('b').unwrap_or(s);
    let s = s.strip_prefix('r')?;
    let hashes = s.chars().take_while(|&c| c == '#').count();
    s[hashes..].starts_with('"').then_some(hashes)
}

/// `'x'` or `'\n'` at the start (not a lifetime): its length.
fn char_literal_len(s: &str) -> Option<usize> {
    let rest = s.strip_prefix('\'')?;
    if let Some(esc) = rest.strip_prefix('\\') {
        return esc.find('\'').map(|e| e + 3);
    }
    let c = rest.chars().next()?;
    rest[c.len_utf8()..]
        .starts_with('\'')
        .then_some(2 + c.len_utf8())
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Every path a `prefix` (`crate::`, `super::super::`) at `at` spells out: its segments, `{a, b::{c,
/// d}}` groups expanded.
fn paths_at(code: &str, at: usize) -> Vec<Vec<String>> {
    fn tree(s: &str, mut i: usize, prefix: Vec<String>, out: &mut Vec<Vec<String>>) -> usize {
        let b = s.as_bytes();
        let mut segs = prefix;
        loop {
            while i < b.len() && (b[i] as char).is_whitespace() {
                i += 1;
            }
            if i < b.len() && b[i] == b'{' {
                i += 1;
                loop {
                    i = tree(s, i, segs.clone(), out);
                    while i < b.len() && (b[i] as char).is_whitespace() {
                        i += 1;
                    }
                    match b.get(i) {
                        Some(b',') => i += 1,
                        Some(b'}') => return i + 1,
                        _ => return i,
                    }
                    while i < b.len() && (b[i] as char).is_whitespace() {
                        i += 1;
                    }
                    if b.get(i) == Some(&b'}') {
                        return i + 1;
                    }
                }
            }
            let start = i;
            while i < s.len() && s[i..].chars().next().is_some_and(is_ident) {
                i += s[i..].chars().next().unwrap().len_utf8();
            }
            if i == start {
                out.push(segs);
                return i;
            }
            segs.push(s[start..i].to_string());
            if s[i..].starts_with("::") {
                i += 2;
            } else {
                // `as name` and the like end the path.
                while i < b.len() && b[i] != b',' && b[i] != b'}' && b[i] != b';' && b[i] != b'\n' {
                    if !(is_ident(b[i] as char) || b[i] == b' ') {
                        break;
                    }
                    i += 1;
                }
                out.push(segs);
                return i;
            }
        }
    }
    let mut out = Vec::new();
    tree(code, at, Vec::new(), &mut out);
    out.retain(|p| !p.is_empty());
    out
}

/// Byte offsets where a whole-word `word` (e.g. `crate::`) starts.
fn occurrences(code: &str, word: &str) -> Vec<usize> {
    code.match_indices(word)
        .map(|(i, _)| i)
        .filter(|&i| {
            !code[..i]
                .chars()
                .next_back()
                .is_some_and(|c| is_ident(c) || c == ':')
        })
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// A file's module path below `src/`: `app/file_browser.rs` → `[app, file_browser]`, `app/mod.rs` →
/// `[app]`.
fn module_path(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut segs: Vec<String> = rel
        .iter()
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    let last = segs.pop().unwrap();
    if last != "mod.rs" {
        segs.push(last.trim_end_matches(".rs").to_string());
    }
    segs
}

/// One path named in a file: where, and the absolute module path it spells.
struct Named {
    line: usize,
    path: Vec<String>,
}

/// Every `crate::…` and `super::…` path of a file, made absolute.
fn named_paths(src: &Path, file: &Path, text: &str) -> Vec<Named> {
    let code = code_of(text);
    let line_of = |i: usize| code[..i].matches('\n').count() + 1;
    let here = module_path(src, file);
    let mut out = Vec::new();
    for i in occurrences(&code, "crate::") {
        for path in paths_at(&code, i + "crate::".len()) {
            out.push(Named {
                line: line_of(i),
                path,
            });
        }
    }
    for i in occurrences(&code, "super::") {
        let mut j = i;
        let mut up = 0;
        while code[j..].starts_with("super::") {
            j += "super::".len();
            up += 1;
        }
        if j != i + up * "super::".len() || code[..i].ends_with("super::") {
            continue;
        }
        let base = here[..here.len().saturating_sub(up)].to_vec();
        for rel in paths_at(&code, j) {
            let mut path = base.clone();
            path.extend(rel);
            out.push(Named {
                line: line_of(i),
                path,
            });
        }
    }
    out
}

/// `(file:line, from, to)` for every import from the same or a higher floor.
fn upward_imports(src: &Path) -> Vec<(String, String, String)> {
    let mut bad = Vec::new();
    for &(module, f) in FLOORS {
        let mut files = Vec::new();
        rust_files(&src.join(module), &mut files);
        for file in files {
            let text = std::fs::read_to_string(&file).unwrap();
            for named in named_paths(src, &file, &text) {
                let to = &named.path[0];
                if to != module && floor(to).is_some_and(|g| g >= f) {
                    bad.push((
                        format!("{}:{}", file.display(), named.line),
                        module.to_string(),
                        to.clone(),
                    ));
                }
            }
        }
    }
    bad
}

/// The edges between the modules one level inside each top module (`app::commands` →
/// `app::file_browser`), with a place that makes each.
fn inner_edges(src: &Path) -> BTreeMap<(String, String), String> {
    let mut edges = BTreeMap::new();
    for &(module, _) in FLOORS {
        let mut files = Vec::new();
        rust_files(&src.join(module), &mut files);
        let inner: BTreeSet<String> = files
            .iter()
            .filter_map(|f| module_path(src, f).get(1).cloned())
            .collect();
        for file in files {
            let here = module_path(src, &file);
            let Some(from) = here.get(1) else { continue };
            let text = std::fs::read_to_string(&file).unwrap();
            for named in named_paths(src, &file, &text) {
                let (Some(top), Some(to)) = (named.path.first(), named.path.get(1)) else {
                    continue;
                };
                if top == module && to != from && inner.contains(to) {
                    edges
                        .entry((format!("{module}::{from}"), format!("{module}::{to}")))
                        .or_insert_with(|| format!("{}:{}", file.display(), named.line));
                }
            }
        }
    }
    edges
}

/// Strongly connected groups of more than one module (Tarjan).
fn cycles(edges: &BTreeMap<(String, String), String>) -> Vec<Vec<String>> {
    let mut next: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (a, b) in edges.keys() {
        next.entry(a).or_default().push(b);
        next.entry(b).or_default();
    }
    struct State<'a> {
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        groups: Vec<Vec<String>>,
    }
    fn visit<'a>(v: &'a str, next: &BTreeMap<&'a str, Vec<&'a str>>, s: &mut State<'a>) {
        let i = s.index.len();
        s.index.insert(v, i);
        s.low.insert(v, i);
        s.stack.push(v);
        for &w in &next[v] {
            if !s.index.contains_key(w) {
                visit(w, next, s);
                let lw = s.low[w];
                s.low.entry(v).and_modify(|l| *l = (*l).min(lw));
            } else if s.stack.contains(&w) {
                let iw = s.index[w];
                s.low.entry(v).and_modify(|l| *l = (*l).min(iw));
            }
        }
        if s.low[v] == s.index[v] {
            let mut group = Vec::new();
            while let Some(w) = s.stack.pop() {
                group.push(w.to_string());
                if w == v {
                    break;
                }
            }
            if group.len() > 1 {
                group.sort();
                s.groups.push(group);
            }
        }
    }
    let mut s = State {
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        groups: Vec::new(),
    };
    for &v in next.keys() {
        if !s.index.contains_key(v) {
            visit(v, &next, &mut s);
        }
    }
    s.groups
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn no_module_imports_from_its_own_floor_or_above() {
    let bad = upward_imports(&src());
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
fn no_cycle_among_the_modules_of_a_floor() {
    let edges = inner_edges(&src());
    assert!(
        edges.len() > 20,
        "the check found only {} edges",
        edges.len()
    );
    let found = cycles(&edges);
    let explain = |group: &Vec<String>| {
        edges
            .iter()
            .filter(|((a, b), _)| group.contains(a) && group.contains(b))
            .map(|((a, b), at)| format!("    {a} → {b} ({at})"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert!(
        found.is_empty(),
        "modules that name each other:\n{}",
        found
            .iter()
            .map(|g| format!("  {}\n{}", g.join(" ↔ "), explain(g)))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn every_top_module_has_a_floor() {
    for e in std::fs::read_dir(src()).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            assert!(floor(&name).is_some(), "src/{name} has no floor in FLOORS");
        }
    }
}

#[test]
fn the_check_sees_grouped_nested_multiline_and_relative_imports() {
    let src = Path::new("/s");
    let file = Path::new("/s/app/tasks.rs");
    let text = "use crate::{\n    io::bvh,\n    motion::{Motion, foot_lock::{self, clean}},\n};\n\
                // use crate::viewport::X;\n\
                let s = \"crate::train::x\";\n\
                let c = '\"'; let x = crate::app::run(crate::timeline::X);\n\
                use super::{commands::Dialog, file_browser as fb};\n\
                /// See [`super::super::model::Dense`].\n";
    let got: Vec<(usize, String)> = named_paths(src, file, text)
        .into_iter()
        .map(|n| (n.line, n.path.join("::")))
        .collect();
    assert_eq!(
        got,
        [
            (1, "io::bvh".to_string()),
            (1, "motion::Motion".to_string()),
            (1, "motion::foot_lock::self".to_string()),
            (1, "motion::foot_lock::clean".to_string()),
            (7, "app::run".to_string()),
            (7, "timeline::X".to_string()),
            (8, "app::commands::Dialog".to_string()),
            (8, "app::file_browser".to_string()),
            (9, "model::Dense".to_string()),
        ]
    );
}

#[test]
fn the_cycle_finder_finds_a_loop_through_three_modules() {
    let mut edges = BTreeMap::new();
    for (a, b) in [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")] {
        edges.insert((a.to_string(), b.to_string()), String::new());
    }
    assert_eq!(cycles(&edges), [vec!["a", "b", "c"]]);
}
