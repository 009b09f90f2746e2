//! Word windows on the full gesticulator sample transcript (77 words, 0.4–26 s, two segments).

use text::{
    Transcript, Vocab, VocabKind, context_chunk_ids, context_frame_ids, read_glove, words_chunk_ids,
};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");

fn transcript() -> Transcript {
    Transcript::from_path(format!(
        "{FIXTURES}/gesticulator_jeremy_howard_transcript.json"
    ))
    .unwrap()
}

/// The GloVe line of `token` in `glove_tiny.txt`, found by a plain scan of the file.
fn glove_line(token: &str) -> i64 {
    let text = std::fs::read_to_string(format!("{FIXTURES}/glove_tiny.txt")).unwrap();
    text.lines()
        .position(|l| l.split(' ').next() == Some(token))
        .unwrap() as i64
}

fn vocab(kind: VocabKind) -> Vocab {
    Vocab::from_words(
        kind,
        read_glove(format!("{FIXTURES}/glove_tiny.txt"), false)
            .unwrap()
            .tokens,
    )
}

#[test]
fn trailing_dot_capitals_and_unknown_words_follow_each_convention() {
    let t = transcript();
    let context = vocab(VocabKind::Context);
    let words = vocab(VocabKind::Words);
    // Frame 215 looks at [9.25, 12.25] s, which starts with "can" (9.3–9.5 s), "do." (9.5–10 s)
    // and "the" (10.3–10.5 s); ContextSeq2Seq drops the one trailing dot: "do." → "do".
    let ids = context_frame_ids(&t, &context, 215);
    assert_eq!(
        ids[..3],
        [
            glove_line("can") + 2,
            glove_line("do") + 2,
            glove_line("the") + 2
        ]
    );
    // WordsSeq2Seq keeps it, so "do." is unknown → 0, like any missing word
    assert_eq!(words.id("do."), 0);
    assert_eq!(words.id("do"), glove_line("do"));
    // Capitals: "New" is lower-cased before lookup; with a GloVe that has "new" it is found.
    let with_new = Vocab::from_words(VocabKind::Context, vec!["the".into(), "new".into()]);
    let new_york = t.words.iter().find(|w| w.word == "New").unwrap();
    assert_eq!(with_new.id(&new_york.word), 3);
    // Unknown words: "it's" (5.7 s) and "algorithm" are not in glove_tiny.
    assert_eq!(context.id("it's"), Vocab::UNK);
    assert_eq!(context.id("algorithm"), Vocab::UNK);
    assert_eq!(words.id("it's"), 0);
}

#[test]
fn a_frame_with_no_words_in_reach_becomes_one_pad() {
    let t = transcript();
    let vocab = vocab(VocabKind::Context);
    // The last word ends at 26 s; frame 560 (28 s) looks at [26.5, 29.5] s.
    assert!(context_frame_ids(&t, &vocab, 560).is_empty());
    let rows = context_chunk_ids(&t, &vocab, 560, 20);
    assert_eq!(rows, vec![vec![Vocab::PAD]; 20]);
    // Also before any word: an empty transcript.
    let empty = Transcript::default();
    assert_eq!(context_chunk_ids(&empty, &vocab, 0, 20), vec![vec![0]; 20]);
}

#[test]
fn rows_of_a_chunk_are_padded_to_its_longest_row() {
    let t = transcript();
    let vocab = vocab(VocabKind::Context);
    // "understand." lies at 25.2–26.0 s: frame f sees it while (f−30)·0.05 ≤ 25.2 and
    // (f+30)·0.05 ≥ 26, i.e. for 490 ≤ f ≤ 533 — not 534, because in float64 504·0.05 is
    // 25.200000000000003 > 25.2, in Python as here. So frames 534..539 of chunk 520..540 see nothing.
    let rows = context_chunk_ids(&t, &vocab, 520, 20);
    assert_eq!(rows.len(), 20);
    let width = rows[0].len();
    assert!(width >= 1);
    assert!(rows.iter().all(|r| r.len() == width));
    for f in 534..540 {
        assert!(context_frame_ids(&t, &vocab, f).is_empty(), "frame {f}");
        assert_eq!(rows[f - 520], vec![0; width]);
    }
    for f in 520..534 {
        let raw = context_frame_ids(&t, &vocab, f);
        assert!(!raw.is_empty());
        assert_eq!(&rows[f - 520][..raw.len()], &raw[..]);
        assert!(rows[f - 520][raw.len()..].iter().all(|&id| id == 0));
    }
    assert!((520..534).any(|f| context_frame_ids(&t, &vocab, f).len() == width));
}

#[test]
fn frame_windows_are_clamped_at_zero_on_the_left_only() {
    let t = transcript();
    let vocab = vocab(VocabKind::Context);
    // Frame 0: [0, 1.5] s holds "deep" (0.4–0.8) and "learning" (0.8–1.3).
    assert_eq!(
        context_frame_ids(&t, &vocab, 0),
        vec![glove_line("deep") + 2, glove_line("learning") + 2]
    );
    // Frame 39: [0.45, 3.45] s no longer holds "deep", which starts at 0.4 s.
    let ids = context_frame_ids(&t, &vocab, 39);
    assert_eq!(ids[0], glove_line("learning") + 2);
}

#[test]
fn words_chunk_window_is_two_seconds_each_side_and_empty_gives_one_pad() {
    let t = transcript();
    let vocab = vocab(VocabKind::Words);
    // Chunk at frame 480 covers 24–25 s, window [22, 27] s: "it shows that computers can listen
    // and understand." (22.4–26 s) — 8 words; "it" and "can" and "and" are in glove_tiny.
    let ids = words_chunk_ids(&t, &vocab, 480, 20);
    assert_eq!(ids.len(), 8);
    assert_eq!(ids[0], glove_line("it"));
    assert_eq!(ids[4], glove_line("can"));
    assert_eq!(ids[7], 0); // "understand." is unknown with its dot kept
    // Chunk at frame 600 (30–31 s): window [28, 33] s is empty → one padding id.
    assert_eq!(words_chunk_ids(&t, &vocab, 600, 20), vec![Vocab::PAD]);
}

#[test]
fn integral_second_times_parse() {
    let t = transcript();
    assert_eq!(t.words.len(), 77);
    let an = &t.words[17];
    assert_eq!((an.word.as_str(), an.start, an.end), ("an", 5.8, 6.0));
    let algorithm = &t.words[18];
    assert_eq!((algorithm.start, algorithm.end), (6.0, 6.5));
    assert_eq!(t.end_time(), 26.0);
}
