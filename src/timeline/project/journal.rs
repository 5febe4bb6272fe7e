//! The recovery journal: every committed change of the document is appended to the recovery file
//! as one line (the whole document, a few KB), written and flushed by a thread in the order the
//! changes happened. A crash or `kill -9` then loses at most the change being written, and recovery
//! takes the newest complete line ([`super::load_recovery_from`]). A save makes the journal moot and
//! discards it; it is compacted to its newest line when it grows large.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};

use super::{recovery_line, Timeline};

/// A journal larger than this is rewritten as its newest line.
const COMPACT_BYTES: u64 = 4 << 20;

enum Op {
    Append(String),
    Discard,
    Flushed(Sender<()>),
}

/// The writer of one recovery file. Dropping it waits for the lines already asked for.
pub struct Journal {
    path: PathBuf,
    tx: Option<Sender<Op>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// The last write error, reported once by whoever takes it.
    error: Arc<Mutex<Option<String>>>,
}

impl Journal {
    pub fn open(path: PathBuf) -> Self {
        let (tx, rx) = mpsc::channel();
        let error = Arc::new(Mutex::new(None));
        let (p, e) = (path.clone(), error.clone());
        let thread = std::thread::Builder::new()
            .name("flexmogen-journal".into())
            .spawn(move || write_loop(&p, rx, &e))
            .expect("journal thread starts");
        Journal {
            path,
            tx: Some(tx),
            thread: Some(thread),
            error,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn send(&self, op: Op) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(op);
        }
    }

    /// Journals the document as it is now (the project file it belongs to, if any).
    pub fn append(&self, tl: &Timeline, project: Option<&Path>) {
        self.send(Op::Append(recovery_line(tl, project)));
    }

    /// Removes the journal (after a save, or when the user discards the recovered work).
    pub fn discard(&self) {
        self.send(Op::Discard);
    }

    /// Waits until everything asked for so far is written.
    pub fn flush(&self) {
        let (tx, rx) = mpsc::channel();
        self.send(Op::Flushed(tx));
        let _ = rx.recv();
    }

    /// A write error since the last call.
    pub fn take_error(&self) -> Option<String> {
        self.error.lock().ok().and_then(|mut e| e.take())
    }
}

impl Drop for Journal {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_loop(path: &Path, rx: Receiver<Op>, error: &Mutex<Option<String>>) {
    let mut file: Option<std::fs::File> = None;
    let mut bytes = 0u64;
    let fail = |e: String| {
        if let Ok(mut slot) = error.lock() {
            *slot = Some(format!("{}: {e}", path.display()));
        }
    };
    for op in rx {
        match op {
            Op::Append(line) => {
                if bytes + line.len() as u64 > COMPACT_BYTES {
                    file = None;
                    if let Err(e) = crate::io::write_atomic(path, format!("{line}\n").as_bytes()) {
                        fail(e.to_string());
                    }
                    bytes = line.len() as u64 + 1;
                    continue;
                }
                if file.is_none() {
                    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                        let _ = std::fs::create_dir_all(dir);
                    }
                    match std::fs::OpenOptions::new()
                        .create(true)
                        .append(true)
                        .open(path)
                    {
                        Ok(f) => {
                            bytes = f.metadata().map_or(0, |m| m.len());
                            file = Some(f);
                        }
                        Err(e) => {
                            fail(e.to_string());
                            continue;
                        }
                    }
                }
                let f = file.as_mut().expect("opened");
                // One write per line, so a crash leaves at most the last line short.
                let mut buf = line.into_bytes();
                buf.push(b'\n');
                match f.write_all(&buf).and_then(|()| f.flush()) {
                    Ok(()) => bytes += buf.len() as u64,
                    Err(e) => fail(e.to_string()),
                }
            }
            Op::Discard => {
                file = None;
                bytes = 0;
                match std::fs::remove_file(path) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => fail(e.to_string()),
                    _ => {}
                }
            }
            Op::Flushed(done) => {
                let _ = done.send(());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::load_recovery_from;
    use super::*;

    #[test]
    fn the_newest_complete_line_is_recovered() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("state/recovery.json");
        let j = Journal::open(path.clone());
        let mut tl = Timeline::demo();
        j.append(&tl, None);
        tl.set_project_dir(Some(d.path().into()));
        let mut second = tl.clone();
        second
            .apply(crate::timeline::Edit::SetLength { frames: 123 })
            .unwrap();
        j.append(&second, Some(&d.path().join("p.json")));
        drop(j);
        let r = load_recovery_from(&path).unwrap().unwrap();
        assert_eq!(r.timeline, second);
        assert_eq!(
            r.project.as_deref(),
            Some(d.path().join("p.json").as_path())
        );

        // A crash in the middle of the next line: the one before is recovered.
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"version\": 1, \"fps\": 30, \"fra");
        std::fs::write(&path, text).unwrap();
        assert_eq!(load_recovery_from(&path).unwrap().unwrap().timeline, second);

        let j = Journal::open(path.clone());
        j.discard();
        j.flush();
        assert!(!path.exists());
    }
}
