//! The word ids FineMotion fed its models for the parity transcript and `glove_tiny.txt`
//! (`words_per_chunk.json` = `dataset[i][3]` of the original, for the 4 chunks of 20 frames).

use text::{Transcript, Vocab, VocabKind, context_chunk_ids, words_chunk_ids};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");

fn json(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(format!("{FIXTURES}/{name}")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn transcript() -> Transcript {
    Transcript::from_path(format!("{FIXTURES}/parity_transcript.json")).unwrap()
}

#[test]
fn context_seq2seq_chunks_match_the_original_exactly() {
    let vocab =
        Vocab::from_glove(VocabKind::Context, format!("{FIXTURES}/glove_tiny.txt")).unwrap();
    assert_eq!(vocab.len(), 64);
    let want: Vec<Vec<Vec<i64>>> =
        serde_json::from_value(json("context_seq2seq_words_per_chunk.json")).unwrap();
    assert_eq!(want.len(), 4);
    let transcript = transcript();
    for (chunk, want) in want.iter().enumerate() {
        let got = context_chunk_ids(&transcript, &vocab, chunk * 20, 20);
        assert_eq!(&got, want, "chunk {chunk}");
    }
}

#[test]
fn words_seq2seq_chunks_match_the_original_exactly() {
    let vocab = Vocab::from_glove(VocabKind::Words, format!("{FIXTURES}/glove_tiny.txt")).unwrap();
    assert_eq!(vocab.len(), 62);
    let want: Vec<Vec<i64>> =
        serde_json::from_value(json("words_seq2seq_words_per_chunk.json")).unwrap();
    assert_eq!(want.len(), 4);
    let transcript = transcript();
    for (chunk, want) in want.iter().enumerate() {
        let got = words_chunk_ids(&transcript, &vocab, chunk * 20, 20);
        assert_eq!(&got, want, "chunk {chunk}");
    }
}

#[test]
fn a_vocab_rebuilt_from_its_word_list_gives_the_same_ids() {
    let transcript = transcript();
    for kind in [VocabKind::Context, VocabKind::Words] {
        let from_file = Vocab::from_glove(kind, format!("{FIXTURES}/glove_tiny.txt")).unwrap();
        let rebuilt = Vocab::from_words(kind, from_file.words().to_vec());
        assert_eq!(rebuilt.len(), from_file.len());
        assert_eq!(rebuilt.words()[0], "the");
        for start in [0, 20, 40, 60] {
            assert_eq!(
                context_chunk_ids(&transcript, &rebuilt, start, 20),
                context_chunk_ids(&transcript, &from_file, start, 20)
            );
        }
    }
}
