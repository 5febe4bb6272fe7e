//! Where each prompt falls among the actions the model was trained on (`model::vocabulary`), worked
//! out on a thread with its own text encoder, so the inspector can say "nearest trained action: walk
//! (0.91)" and mark a prompt the model never saw, without waiting for a generation.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, Sender};

use super::generation::Notify;
use crate::model::text::TextEncoder;
use crate::model::vocabulary::{self, Nearest, Vocabulary, VocabularyIndex};

enum Reply {
    Ready(Box<Vocabulary>),
    Placed(String, Option<Nearest>),
    Failed(String),
}

/// The checker's state in the app: the vocabulary once loaded, and each prompt's place.
pub struct PromptCheck {
    tx: Option<Sender<String>>,
    rx: Receiver<Reply>,
    pub vocabulary: Option<Vocabulary>,
    /// Why there is none (no `vocabulary.json`, or it could not be read).
    pub unavailable: Option<String>,
    placed: HashMap<String, Option<Nearest>>,
    asked: std::collections::HashSet<String>,
}

impl PromptCheck {
    /// Loads the vocabulary of `model_dir` and the text encoder of `text_dir` on a thread.
    pub fn start(model_dir: PathBuf, text_dir: PathBuf, notify: Notify) -> Self {
        let (tx, prompts) = mpsc::channel::<String>();
        let (replies, rx) = mpsc::channel();
        std::thread::Builder::new()
            .name("flexmogen-prompt-check".into())
            .spawn(move || {
                crate::inference::worker::lowest_thread_priority();
                let send = |r: Reply| {
                    let _ = replies.send(r);
                    notify();
                };
                let index = match vocabulary::load(&model_dir) {
                    Ok(Some(v)) => TextEncoder::load(&text_dir)
                        .map_err(|e| e.to_string())
                        .and_then(|mut enc| VocabularyIndex::build(v, &mut enc).map(|i| (i, enc))),
                    Ok(None) => Err(format!(
                        "{} has no {}",
                        model_dir.display(),
                        vocabulary::VOCABULARY_FILE
                    )),
                    Err(e) => Err(e),
                };
                let (index, mut enc) = match index {
                    Ok(x) => x,
                    Err(e) => return send(Reply::Failed(e)),
                };
                send(Reply::Ready(Box::new(index.vocabulary.clone())));
                for p in prompts {
                    let place = enc
                        .encode(&[p.as_str()])
                        .ok()
                        .and_then(|e| index.nearest(&e[0]));
                    send(Reply::Placed(p, place));
                }
            })
            .expect("prompt check thread starts");
        PromptCheck {
            tx: Some(tx),
            rx,
            vocabulary: None,
            unavailable: None,
            placed: HashMap::new(),
            asked: Default::default(),
        }
    }

    /// A checker that knows nothing (tests, the simulated backend).
    pub fn none() -> Self {
        let (_, rx) = mpsc::channel();
        PromptCheck {
            tx: None,
            rx,
            vocabulary: None,
            unavailable: Some("no model loaded".into()),
            placed: HashMap::new(),
            asked: Default::default(),
        }
    }

    pub fn poll(&mut self) {
        while let Ok(r) = self.rx.try_recv() {
            match r {
                Reply::Ready(v) => self.vocabulary = Some(*v),
                Reply::Placed(p, n) => {
                    self.placed.insert(p, n);
                }
                Reply::Failed(e) => {
                    self.unavailable = Some(e);
                    self.tx = None;
                }
            }
        }
    }

    /// The prompt's place if already known, without asking.
    pub fn placed(&self, prompt: &str) -> Option<&Nearest> {
        self.placed.get(prompt.trim()).and_then(Option::as_ref)
    }

    /// The prompt's place among the trained actions: `None` until known (it is then asked for).
    pub fn place(&mut self, prompt: &str) -> Option<&Nearest> {
        let p = prompt.trim();
        if p.is_empty() {
            return None;
        }
        if !self.asked.contains(p) {
            if let Some(tx) = &self.tx {
                self.asked.insert(p.to_string());
                let _ = tx.send(p.to_string());
            }
        }
        self.placed.get(p).and_then(Option::as_ref)
    }
}
