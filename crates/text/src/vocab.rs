//! Word → embedding id, in the two conventions of the original models (spec §3.2).

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

use crate::{TextError, read_glove};

/// Which model's vocabulary convention applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VocabKind {
    /// ContextSeq2Seq: `<PAD>` = 0, `<UNK>` = 1, GloVe line i → id i + 2; one trailing '.' is
    /// dropped and the word lower-cased; unknown → 1.
    Context,
    /// WordsSeq2Seq: GloVe line i → id i (0 = "the"); lower-cased only; unknown and padding → 0.
    Words,
}

/// A token → id table built exactly as the original `Vocab.__init__` builds `token_to_idx`.
#[derive(Debug, Clone)]
pub struct Vocab {
    kind: VocabKind,
    words: Vec<String>,
    ids: HashMap<String, i64>,
}

impl Vocab {
    /// Padding id of both conventions (`<PAD>` for Context, "the" for Words).
    pub const PAD: i64 = 0;
    /// Unknown-word id of the Context convention.
    pub const UNK: i64 = 1;

    /// Builds the vocabulary from GloVe tokens in file order (what [`Vocab::words`] returns).
    pub fn from_words(kind: VocabKind, words: Vec<String>) -> Self {
        let mut ids = HashMap::with_capacity(words.len() + 2);
        if kind == VocabKind::Context {
            ids.insert("<PAD>".to_string(), Self::PAD);
            ids.insert("<UNK>".to_string(), Self::UNK);
        }
        for word in &words {
            // spec §3.2: `token_to_idx[word] = len(token_to_idx)`; a repeated token does not grow the
            // table, so it takes the id the next new token will also get — kept for identical ids.
            let next = ids.len() as i64;
            ids.insert(word.clone(), next);
        }
        Self { kind, words, ids }
    }

    /// Reads the tokens of a GloVe text file (vectors are skipped) and builds the vocabulary.
    pub fn from_glove(kind: VocabKind, path: impl AsRef<Path>) -> Result<Self, TextError> {
        Ok(Self::from_words(kind, read_glove(path, false)?.tokens))
    }

    /// The convention this vocabulary follows.
    pub fn kind(&self) -> VocabKind {
        self.kind
    }

    /// The GloVe tokens in file order, without `<PAD>`/`<UNK>` (store these to rebuild the vocab).
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// Number of rows of the model's embedding table (GloVe lines, plus 2 for Context).
    pub fn len(&self) -> usize {
        match self.kind {
            VocabKind::Context => self.words.len() + 2,
            VocabKind::Words => self.words.len(),
        }
    }

    /// Whether the embedding table would have no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The id an unknown word gets.
    pub fn unknown_id(&self) -> i64 {
        match self.kind {
            VocabKind::Context => Self::UNK,
            VocabKind::Words => Self::PAD,
        }
    }

    /// The id of a transcript word, with this convention's normalisation.
    pub fn id(&self, word: &str) -> i64 {
        let word = match self.kind {
            // spec §3.2: exactly one trailing '.' is removed, before lower-casing.
            VocabKind::Context => word.strip_suffix('.').unwrap_or(word),
            VocabKind::Words => word,
        };
        let key = if word.chars().any(char::is_uppercase) || !word.is_ascii() {
            Cow::Owned(word.to_lowercase())
        } else {
            Cow::Borrowed(word)
        };
        self.ids
            .get(key.as_ref())
            .copied()
            .unwrap_or_else(|| self.unknown_id())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(list: &[&str]) -> Vec<String> {
        list.iter().map(|w| w.to_string()).collect()
    }

    #[test]
    fn context_ids_are_offset_by_pad_and_unk() {
        let v = Vocab::from_words(VocabKind::Context, words(&["the", ",", ".", "deep"]));
        assert_eq!(v.len(), 6);
        assert_eq!(v.id("the"), 2);
        assert_eq!(v.id("deep"), 5);
        assert_eq!(v.id("Deep."), 5);
        assert_eq!(v.id("zebra"), Vocab::UNK);
        // only one dot goes: "deep.." → "deep." which is unknown
        assert_eq!(v.id("deep.."), Vocab::UNK);
        // the word "." itself loses its dot and becomes the empty string → unknown
        assert_eq!(v.id("."), Vocab::UNK);
        assert_eq!(v.id(","), 3);
        // the special tokens are keys too, but lookups are lower-cased
        assert_eq!(v.id("<PAD>"), Vocab::UNK);
    }

    #[test]
    fn words_ids_are_glove_lines_and_keep_dots() {
        let v = Vocab::from_words(VocabKind::Words, words(&["the", ",", ".", "deep"]));
        assert_eq!(v.len(), 4);
        assert_eq!(v.id("the"), 0);
        assert_eq!(v.id("DEEP"), 3);
        assert_eq!(v.id("deep."), 0);
        assert_eq!(v.id("."), 2);
        assert_eq!(v.id("zebra"), 0);
    }

    #[test]
    fn non_ascii_words_are_lower_cased_like_python() {
        let v = Vocab::from_words(VocabKind::Words, words(&["x", "äpfel", "straße"]));
        assert_eq!(v.id("ÄPFEL"), 1);
        assert_eq!(v.id("Straße"), 2);
    }

    #[test]
    fn repeated_tokens_take_ids_as_the_python_dict_does() {
        // token_to_idx: a→0, b→1, a→2 (len is still 2), c→2: "a" and "c" share id 2.
        let v = Vocab::from_words(VocabKind::Words, words(&["a", "b", "a", "c"]));
        assert_eq!((v.id("a"), v.id("b"), v.id("c")), (2, 1, 2));
        assert_eq!(v.len(), 4);
        let v = Vocab::from_words(VocabKind::Context, words(&["<UNK>", "x"]));
        assert_eq!(v.id("x"), 2);
    }
}
